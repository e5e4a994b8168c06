// Deterministic grid accumulator: every contribution is rounded to a 64-bit fixed-point integer
// (two u32 words, low then high, two's complement) and summed with integer atomics. Integer
// addition is associative, so the sums, and everything after them, are bit-identical run to run
// whatever order the threads arrive in. 8 words per node (momentum xyz, mass).
// params.scales: x = momentum scale, y = mass scale, z/w = their inverses.

@group(0) @binding(11) var<storage, read_write> grid_acc: array<atomic<u32>>;

const TWO32: f32 = 4294967296.0;

fn acc_scale(c: u32) -> f32 {
    return select(params.scales.x, params.scales.y, c == 3u);
}

fn acc_add(slot: u32, c: u32, v: f32) {
    let y = v * acc_scale(c);
    // |y| below 2^62 keeps the high word's sign bit meaningful; clamp far outliers (they mean an
    // unstable run, which the stability guard reports).
    let a = min(abs(y), 4.0e18);
    var hi = u32(floor(a / TWO32));
    var lo = u32(a - f32(hi) * TWO32);
    if y < 0.0 {
        lo = ~lo + 1u;
        hi = ~hi + select(0u, 1u, lo == 0u);
    }
    let i = (slot * 4u + c) * 2u;
    let old = atomicAdd(&grid_acc[i], lo);
    let carry = select(0u, 1u, old + lo < old);
    let h = hi + carry;
    if h != 0u {
        atomicAdd(&grid_acc[i + 1u], h);
    }
}

fn acc_read(slot: u32, c: u32) -> f32 {
    let i = (slot * 4u + c) * 2u;
    var lo = atomicLoad(&grid_acc[i]);
    var hi = atomicLoad(&grid_acc[i + 1u]);
    let negative = (hi & 0x80000000u) != 0u;
    if negative {
        lo = ~lo + 1u;
        hi = ~hi + select(0u, 1u, lo == 0u);
    }
    let magnitude = f32(hi) * TWO32 + f32(lo);
    let inv = select(params.scales.z, params.scales.w, c == 3u);
    return select(magnitude, -magnitude, negative) * inv;
}

fn acc_clear(slot: u32) {
    for (var c = 0u; c < 8u; c++) { atomicStore(&grid_acc[slot * 8u + c], 0u); }
}
