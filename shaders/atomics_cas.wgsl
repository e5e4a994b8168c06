// Grid accumulator for adapters without float atomics: a compare-exchange loop on the f32's bits.
// 4 words per node (momentum xyz, mass); order-dependent like native float atomics.

@group(0) @binding(11) var<storage, read_write> grid_acc: array<atomic<u32>>;

fn acc_add(slot: u32, c: u32, v: f32) {
    let i = slot * 4u + c;
    var old = atomicLoad(&grid_acc[i]);
    loop {
        let updated = bitcast<u32>(bitcast<f32>(old) + v);
        let r = atomicCompareExchangeWeak(&grid_acc[i], old, updated);
        if r.exchanged {
            break;
        }
        old = r.old_value;
    }
}

fn acc_read(slot: u32, c: u32) -> f32 {
    return bitcast<f32>(atomicLoad(&grid_acc[slot * 4u + c]));
}

fn acc_clear(slot: u32) {
    for (var c = 0u; c < 4u; c++) { atomicStore(&grid_acc[slot * 4u + c], 0u); }
}
