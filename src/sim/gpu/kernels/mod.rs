//! One host module per WGSL kernel file (wgsparkl's pairing): `kernels/NAME.rs` beside
//! `shaders/NAME.wgsl`. Each entry point gets its own bind-group layout over exactly the named
//! buffers it uses ([`Slot`]) and a `dispatch()`; a test checks each list against what naga
//! sees the entry point use, so a kernel cannot bind less (or more) than its WGSL reads.

pub mod blocks;
pub mod frame;
pub mod g2p;
pub mod grid_update;
pub mod nacc_probe;
pub mod p2g;
pub mod pins;
pub mod rigid;
pub mod total_deformation;

use super::buffers::Buffers;
use super::context::GpuContext;
pub use super::layout::Slot;
use super::shaders::{self, AtomicsMode, ShaderError};

/// One entry point: its pipeline and its own bind-group layout over `slots`.
pub struct Kernel {
    pub entry: &'static str,
    pub slots: &'static [Slot],
    layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
}

/// Compiles `file` (includes resolved for `mode`) through naga's WGSL front end, the same
/// validation the tests run.
pub fn module(ctx: &GpuContext, file: &str, mode: AtomicsMode) -> Result<wgpu::ShaderModule, ShaderError> {
    let src = shaders::compose(file, mode)?;
    shaders::validate(&src, mode)?;
    Ok(ctx.device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(file),
        source: wgpu::ShaderSource::Wgsl(src.into()),
    }))
}

impl Kernel {
    pub fn new(
        ctx: &GpuContext,
        module: &wgpu::ShaderModule,
        entry: &'static str,
        slots: &'static [Slot],
        params_size: u64,
    ) -> Kernel {
        let entries: Vec<_> = slots.iter().map(|s| s.layout_entry(params_size)).collect();
        let layout = ctx
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(entry), entries: &entries });
        let pipeline_layout = ctx.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(entry),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = ctx.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(entry),
            layout: Some(&pipeline_layout),
            module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        });
        Kernel { entry, slots, layout, pipeline }
    }

    /// The bind group of this kernel's slots over the solver's buffers.
    pub fn bind(&self, ctx: &GpuContext, buffers: &Buffers, params_size: u64) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry> = self
            .slots
            .iter()
            .map(|&slot| {
                let buffer = buffers.get(slot);
                let resource = if slot == Slot::Params {
                    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer,
                        offset: 0,
                        size: wgpu::BufferSize::new(params_size),
                    })
                } else {
                    buffer.as_entire_binding()
                };
                wgpu::BindGroupEntry { binding: slot.binding(), resource }
            })
            .collect();
        ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(self.entry),
            layout: &self.layout,
            entries: &entries,
        })
    }

    /// Records one dispatch of `groups` workgroups with substep parameters at `params_offset`.
    pub fn dispatch(
        &self,
        pass: &mut wgpu::ComputePass,
        group: &wgpu::BindGroup,
        params_offset: u32,
        groups: (u32, u32),
    ) {
        let offsets: &[u32] = if self.slots.contains(&Slot::Params) { &[params_offset] } else { &[] };
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, group, offsets);
        pass.dispatch_workgroups(groups.0, groups.1, 1);
    }
}

/// Every MPM kernel of a solver.
pub struct Kernels {
    pub blocks: blocks::Blocks,
    pub p2g: p2g::P2g,
    pub grid_update: grid_update::GridUpdate,
    pub g2p: g2p::G2p,
    pub frame: frame::Frame,
    pub total_deformation: total_deformation::TotalDeformation,
    pub rigid: rigid::Rigid,
    pub pins: pins::Pins,
}

/// The bind groups of [`Kernels`] over one set of buffers (rebuilt when the grid grows).
pub struct BindGroups {
    pub clear_blocks: wgpu::BindGroup,
    pub mark_blocks: wgpu::BindGroup,
    pub compact_blocks: wgpu::BindGroup,
    pub clear_grid: wgpu::BindGroup,
    pub p2g: wgpu::BindGroup,
    pub grid_update: wgpu::BindGroup,
    pub g2p: wgpu::BindGroup,
    pub contact: wgpu::BindGroup,
    pub polar_quaternions: wgpu::BindGroup,
    pub total_deformation: wgpu::BindGroup,
    pub rigid_sums: wgpu::BindGroup,
    pub rigid_apply: wgpu::BindGroup,
    pub pin_apply: wgpu::BindGroup,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, mode: AtomicsMode, params_size: u64) -> Result<Kernels, ShaderError> {
        Ok(Kernels {
            blocks: blocks::Blocks::new(ctx, mode, params_size)?,
            p2g: p2g::P2g::new(ctx, mode, params_size)?,
            grid_update: grid_update::GridUpdate::new(ctx, mode, params_size)?,
            g2p: g2p::G2p::new(ctx, mode, params_size)?,
            frame: frame::Frame::new(ctx, mode, params_size)?,
            total_deformation: total_deformation::TotalDeformation::new(ctx, mode, params_size)?,
            rigid: rigid::Rigid::new(ctx, mode, params_size)?,
            pins: pins::Pins::new(ctx, mode, params_size)?,
        })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &Buffers, params_size: u64) -> BindGroups {
        BindGroups {
            clear_blocks: self.blocks.clear_blocks.bind(ctx, b, params_size),
            mark_blocks: self.blocks.mark_blocks.bind(ctx, b, params_size),
            compact_blocks: self.blocks.compact_blocks.bind(ctx, b, params_size),
            clear_grid: self.blocks.clear_grid.bind(ctx, b, params_size),
            p2g: self.p2g.kernel.bind(ctx, b, params_size),
            grid_update: self.grid_update.kernel.bind(ctx, b, params_size),
            g2p: self.g2p.kernel.bind(ctx, b, params_size),
            contact: self.g2p.contact.bind(ctx, b, params_size),
            polar_quaternions: self.frame.kernel.bind(ctx, b, params_size),
            total_deformation: self.total_deformation.kernel.bind(ctx, b, params_size),
            rigid_sums: self.rigid.sums.bind(ctx, b, params_size),
            rigid_apply: self.rigid.apply.bind(ctx, b, params_size),
            pin_apply: self.pins.kernel.bind(ctx, b, params_size),
        }
    }
}

/// Workgroup counts for `items` threads (64 per group), split over y past 65535 groups.
pub fn groups_for_threads(items: u64) -> (u32, u32) {
    groups(items.div_ceil(64))
}

/// `count` workgroups as (x, y) with x ≤ 65535.
pub fn groups(count: u64) -> (u32, u32) {
    if count <= 65535 {
        (count as u32, 1)
    } else {
        (65535, count.div_ceil(65535) as u32)
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use super::*;

    /// The bindings naga sees `entry` of `file` use (directly or through functions it calls).
    fn used_bindings(file: &str, entry: &str) -> BTreeSet<u32> {
        let src = shaders::compose(file, AtomicsMode::CompareExchange).unwrap();
        let module = shaders::validate(&src, AtomicsMode::CompareExchange).unwrap();
        let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), Default::default())
            .validate(&module)
            .unwrap();
        let index = module.entry_points.iter().position(|e| e.name == entry).unwrap();
        let ep = info.get_entry_point(index);
        module
            .global_variables
            .iter()
            .filter(|(h, _)| !ep[*h].is_empty())
            .filter_map(|(_, g)| g.binding.as_ref().map(|b| b.binding))
            .collect()
    }

    #[test]
    fn every_kernel_binds_exactly_the_buffers_its_wgsl_uses() {
        let mut wrong = Vec::new();
        for (file, entry, slots) in [
            ("blocks.wgsl", "clear_blocks", blocks::CLEAR_BLOCKS),
            ("blocks.wgsl", "mark_blocks", blocks::MARK_BLOCKS),
            ("blocks.wgsl", "compact_blocks", blocks::COMPACT_BLOCKS),
            ("blocks.wgsl", "clear_grid", blocks::CLEAR_GRID),
            ("p2g.wgsl", p2g::ENTRY, p2g::SLOTS),
            ("grid_update.wgsl", grid_update::ENTRY, grid_update::SLOTS),
            ("g2p.wgsl", g2p::ENTRY, g2p::SLOTS),
            ("g2p.wgsl", g2p::CONTACT_ENTRY, g2p::CONTACT_SLOTS),
            ("frame.wgsl", frame::ENTRY, frame::SLOTS),
            ("total_deformation.wgsl", total_deformation::ENTRY, total_deformation::SLOTS),
            ("rigid.wgsl", "rigid_sums", rigid::SUMS),
            ("rigid.wgsl", "rigid_apply", rigid::APPLY),
            ("pins.wgsl", pins::ENTRY, pins::SLOTS),
        ] {
            let declared: BTreeSet<u32> = slots.iter().map(|s| s.binding()).collect();
            let used = used_bindings(file, entry);
            if declared != used {
                wrong.push(format!("{file} `{entry}`: declares {declared:?}, its WGSL uses {used:?}"));
            }
        }
        assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    }

    #[test]
    fn slot_numbers_are_the_wgsl_bindings() {
        // common.wgsl declares the globals in slot order; the grid accumulator lives in the atomics files.
        let src = shaders::compose("p2g.wgsl", AtomicsMode::CompareExchange).unwrap();
        let module = shaders::validate(&src, AtomicsMode::CompareExchange).unwrap();
        let names = [
            "params",
            "materials",
            "pos",
            "vel",
            "material_id",
            "defgrad",
            "affine",
            "plastic",
            "block_table",
            "block_list",
            "stats",
            "grid_acc",
            "grid_v",
            "rotation",
            "total_defgrad",
            "rigid_body",
            "rigid_members",
            "rigid_offsets",
            "rigid_state",
            "mesh_table",
            "mesh_phi",
        ];
        for (slot, name) in Slot::ALL.iter().zip(names) {
            let g = module.global_variables.iter().find(|(_, g)| g.name.as_deref() == Some(name)).map(|(_, g)| g);
            let binding = g.and_then(|g| g.binding.as_ref()).map(|b| b.binding);
            assert_eq!(binding, Some(slot.binding()), "{name}");
        }
    }
}
