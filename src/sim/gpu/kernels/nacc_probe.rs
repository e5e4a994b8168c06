//! Host side of `shaders/nacc_probe.wgsl`: runs the GPU's NACC return map on a list of trial
//! states, for parity with its CPU twin `sim::models::nacc` (tests, and `yield-map` comparisons).

use wgpu::util::DeviceExt;

use crate::sim::error::SimError;
use crate::sim::params::ReturnMap;

use crate::sim::gpu::context::GpuContext;
use crate::sim::gpu::layout::{return_map_code, shader_k};
use crate::sim::gpu::shaders::AtomicsMode;

/// One trial state and the map to apply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbeInput {
    pub p_tr: f32,
    pub q_tr: f32,
    pub p0: f32,
    pub beta: f32,
    pub m: f32,
    /// Pseudo-centre exponent; `f32::INFINITY` for the centre map.
    pub k: f32,
    pub map: ReturnMap,
}

/// The projected (p, q), the case (0 elastic, 1 right tip, 2 left tip, 3 interior) and y(p, q).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbeOutput {
    pub p: f32,
    pub q: f32,
    pub case: u32,
    pub y: f32,
}

pub fn project_on_gpu(ctx: &GpuContext, inputs: &[ProbeInput]) -> Result<Vec<ProbeOutput>, SimError> {
    if inputs.is_empty() {
        return Ok(Vec::new());
    }
    let module = super::module(ctx, "nacc_probe.wgsl", AtomicsMode::CompareExchange)
        .map_err(|e| SimError::BackendUnavailable(format!("gpu backend: nacc probe shader: {e}")))?;
    // Two buffers of its own (trial states in, projections out): the layout comes from the shader.
    let pipe = ctx.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("nacc_probe"),
        layout: None,
        module: &module,
        entry_point: Some("nacc_probe"),
        compilation_options: Default::default(),
        cache: None,
    });
    let data: Vec<[f32; 4]> = inputs
        .iter()
        .flat_map(|i| [[i.p_tr, i.q_tr, i.p0, i.beta], [i.m, shader_k(i.k), return_map_code(i.map) as f32, 0.0]])
        .collect();
    let input = ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("probe in"),
        contents: bytemuck::cast_slice(&data),
        usage: wgpu::BufferUsages::STORAGE,
    });
    let out_size = inputs.len() as u64 * 16;
    let output = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("probe out"),
        size: out_size,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let bg = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("probe"),
        layout: &pipe.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry { binding: 0, resource: input.as_entire_binding() },
            wgpu::BindGroupEntry { binding: 1, resource: output.as_entire_binding() },
        ],
    });
    let mut enc = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("probe") });
    {
        let mut pass =
            enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("probe"), timestamp_writes: None });
        pass.set_pipeline(&pipe);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups((inputs.len() as u32).div_ceil(64), 1, 1);
    }
    ctx.queue.submit([enc.finish()]);
    let raw = ctx.read_buffer(&output, out_size)?;
    let vals: Vec<[f32; 4]> = bytemuck::pod_collect_to_vec(&raw[..out_size as usize]);
    Ok(vals.iter().map(|v| ProbeOutput { p: v[0], q: v[1], case: v[2] as u32, y: v[3] }).collect())
}
