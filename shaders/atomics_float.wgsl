// Grid accumulator with native float atomics (SHADER_FLOAT32_ATOMIC): 4 words per node
// (momentum xyz, mass). Fastest; the summation order, and so the last bits, vary run to run.

@group(0) @binding(11) var<storage, read_write> grid_acc: array<atomic<f32>>;

fn acc_add(slot: u32, c: u32, v: f32) {
    atomicAdd(&grid_acc[slot * 4u + c], v);
}

fn acc_read(slot: u32, c: u32) -> f32 {
    return atomicLoad(&grid_acc[slot * 4u + c]);
}

fn acc_clear(slot: u32) {
    for (var c = 0u; c < 4u; c++) { atomicStore(&grid_acc[slot * 4u + c], 0.0); }
}
