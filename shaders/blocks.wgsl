// Sparse grid: each substep, mark the 4×4×4-node blocks that particles' stencils touch, give
// each marked block a slot in the grid arrays, and clear those slots. Grid memory is allocated
// only for slots (the host sizes the capacity from the blocks in use and grows it on overflow).

//#include "common.wgsl"
//#include "atomics.wgsl"

@compute @workgroup_size(64)
fn clear_blocks(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = thread_index(wid, nwg, lid);
    let total = params.blocks.x * params.blocks.y * params.blocks.z;
    if i < total {
        atomicStore(&block_table[i], BLOCK_EMPTY);
    }
    if i == 0u {
        // fold the previous substep's figures into the batch's, then start this substep's
        atomicMax(&stats[STAT_MAX_ACTIVE], atomicLoad(&stats[STAT_ACTIVE_BLOCKS]));
        atomicMax(&stats[STAT_BATCH_MAX_SPEED], atomicLoad(&stats[STAT_MAX_SPEED]));
        atomicStore(&stats[STAT_ACTIVE_BLOCKS], 0u);
        atomicStore(&stats[STAT_MAX_SPEED], 0u);
    }
}

@compute @workgroup_size(64)
fn mark_blocks(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let p = thread_index(wid, nwg, lid);
    if p >= params.nodes.w {
        return;
    }
    if (material_id[p] & INACTIVE) != 0u {
        return;
    }
    let base = stencil_base(pos[p].xyz);
    if !stencil_inside(base) {
        return;
    }
    let lo = vec3<u32>(base) >> vec3<u32>(2u);
    let hi = (vec3<u32>(base) + vec3<u32>(2u)) >> vec3<u32>(2u);
    for (var z = lo.z; z <= hi.z; z++) {
        for (var y = lo.y; y <= hi.y; y++) {
            for (var x = lo.x; x <= hi.x; x++) {
                atomicStore(&block_table[block_key(vec3<u32>(x, y, z))], BLOCK_MARKED);
            }
        }
    }
}

@compute @workgroup_size(64)
fn compact_blocks(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = thread_index(wid, nwg, lid);
    let total = params.blocks.x * params.blocks.y * params.blocks.z;
    if i >= total || atomicLoad(&block_table[i]) != BLOCK_MARKED {
        return;
    }
    let slot = atomicAdd(&stats[STAT_ACTIVE_BLOCKS], 1u);
    if slot < params.blocks.w {
        atomicStore(&block_table[i], slot);
        block_list[slot] = i;
    } else {
        // Out of capacity: the host sees the flag, grows the grid and redoes the frame.
        atomicStore(&block_table[i], BLOCK_EMPTY);
        atomicMax(&stats[STAT_OVERFLOW], 1u);
    }
}

/// One workgroup per block slot, one thread per node.
@compute @workgroup_size(64)
fn clear_grid(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let block = wid.y * nwg.x + wid.x;
    if block >= min(atomicLoad(&stats[STAT_ACTIVE_BLOCKS]), params.blocks.w) {
        return;
    }
    acc_clear(block * 64u + lid);
}
