//! Host side of `shaders/blocks.wgsl`: the sparse grid's block table (clear, mark the blocks
//! particles touch, compact them into the block list) and clearing the active blocks' nodes.

use super::{module, Kernel, Slot};
use crate::sim::gpu::context::GpuContext;
use crate::sim::gpu::shaders::{AtomicsMode, ShaderError};

pub const CLEAR_BLOCKS: &[Slot] = &[Slot::Params, Slot::BlockTable, Slot::Stats];
pub const MARK_BLOCKS: &[Slot] = &[Slot::Params, Slot::Pos, Slot::MaterialId, Slot::BlockTable];
pub const COMPACT_BLOCKS: &[Slot] = &[Slot::Params, Slot::BlockTable, Slot::BlockList, Slot::Stats];
pub const CLEAR_GRID: &[Slot] = &[Slot::Params, Slot::Stats, Slot::GridAcc];

pub struct Blocks {
    pub clear_blocks: Kernel,
    pub mark_blocks: Kernel,
    pub compact_blocks: Kernel,
    pub clear_grid: Kernel,
}

impl Blocks {
    pub fn new(ctx: &GpuContext, mode: AtomicsMode, params_size: u64) -> Result<Blocks, ShaderError> {
        let m = module(ctx, "blocks.wgsl", mode)?;
        Ok(Blocks {
            clear_blocks: Kernel::new(ctx, &m, "clear_blocks", CLEAR_BLOCKS, params_size),
            mark_blocks: Kernel::new(ctx, &m, "mark_blocks", MARK_BLOCKS, params_size),
            compact_blocks: Kernel::new(ctx, &m, "compact_blocks", COMPACT_BLOCKS, params_size),
            clear_grid: Kernel::new(ctx, &m, "clear_grid", CLEAR_GRID, params_size),
        })
    }
}
