//! The bind group layout every MPM kernel shares, the compute pipelines, and the buffers.

use super::context::GpuContext;
use super::shaders::{self, AtomicsMode};

/// Binding numbers of common.wgsl.
pub const B_PARAMS: u32 = 0;
pub const B_MATERIALS: u32 = 1;
pub const B_POS: u32 = 2;
pub const B_VEL: u32 = 3;
pub const B_MATERIAL_ID: u32 = 4;
pub const B_DEFGRAD: u32 = 5;
pub const B_AFFINE: u32 = 6;
pub const B_PLASTIC: u32 = 7;
pub const B_BLOCK_TABLE: u32 = 8;
pub const B_BLOCK_LIST: u32 = 9;
pub const B_STATS: u32 = 10;
pub const B_GRID_ACC: u32 = 11;
pub const B_GRID_V: u32 = 12;
pub const B_ROTATION: u32 = 13;
pub const BINDINGS: u32 = 14;

pub struct Pipelines {
    pub layout: wgpu::BindGroupLayout,
    pub clear_blocks: wgpu::ComputePipeline,
    pub mark_blocks: wgpu::ComputePipeline,
    pub compact_blocks: wgpu::ComputePipeline,
    pub clear_grid: wgpu::ComputePipeline,
    pub p2g: wgpu::ComputePipeline,
    pub grid_update: wgpu::ComputePipeline,
    pub g2p: wgpu::ComputePipeline,
    pub polar_quaternions: wgpu::ComputePipeline,
}

fn storage_entry(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// Compiles a module through naga's WGSL front end (the same validation the tests run).
pub fn module(ctx: &GpuContext, entry: &str, mode: AtomicsMode) -> Result<wgpu::ShaderModule, shaders::ShaderError> {
    let src = shaders::compose(entry, mode)?;
    shaders::validate(&src, mode)?;
    Ok(ctx.device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(entry),
        source: wgpu::ShaderSource::Wgsl(src.into()),
    }))
}

pub fn pipeline(
    ctx: &GpuContext,
    layout: Option<&wgpu::PipelineLayout>,
    module: &wgpu::ShaderModule,
    entry: &str,
) -> wgpu::ComputePipeline {
    ctx.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(entry),
        layout,
        module,
        entry_point: Some(entry),
        compilation_options: Default::default(),
        cache: None,
    })
}

impl Pipelines {
    pub fn new(ctx: &GpuContext, mode: AtomicsMode, params_size: u64) -> Result<Pipelines, shaders::ShaderError> {
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: B_PARAMS,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: true,
                min_binding_size: wgpu::BufferSize::new(params_size),
            },
            count: None,
        }];
        entries.push(storage_entry(B_MATERIALS, true));
        for b in B_POS..BINDINGS {
            entries.push(storage_entry(b, false));
        }
        let layout = ctx
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some("mpm"), entries: &entries });
        let pl = ctx.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("mpm"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let blocks = module(ctx, "blocks.wgsl", mode)?;
        let p2g = module(ctx, "p2g.wgsl", mode)?;
        let grid = module(ctx, "grid_update.wgsl", mode)?;
        let g2p = module(ctx, "g2p.wgsl", mode)?;
        let frame = module(ctx, "frame.wgsl", mode)?;
        Ok(Pipelines {
            clear_blocks: pipeline(ctx, Some(&pl), &blocks, "clear_blocks"),
            mark_blocks: pipeline(ctx, Some(&pl), &blocks, "mark_blocks"),
            compact_blocks: pipeline(ctx, Some(&pl), &blocks, "compact_blocks"),
            clear_grid: pipeline(ctx, Some(&pl), &blocks, "clear_grid"),
            p2g: pipeline(ctx, Some(&pl), &p2g, "p2g"),
            grid_update: pipeline(ctx, Some(&pl), &grid, "grid_update"),
            g2p: pipeline(ctx, Some(&pl), &g2p, "g2p"),
            polar_quaternions: pipeline(ctx, Some(&pl), &frame, "polar_quaternions"),
            layout,
        })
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
