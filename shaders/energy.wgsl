// The per-substep energy guard, as the CPU's `EnergyGuard` checks every substep: each particle
// workgroup sums its particles' kinetic, potential (height above the domain's low corner along
// −g) and elastic energy (V0 ψ, written by P2G), and one workgroup adds those sums and flags the
// first substep whose total passes the limit. The host reads the flag with the batch's stats, so
// the check costs no read-back of its own.

//#include "common.wgsl"

var<workgroup> group_sums: array<f32, 64>;

@compute @workgroup_size(64)
fn energy_sums(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let p = thread_index(wid, nwg, lid);
    var e = 0.0;
    // frozen (inactive) particles are left out: the host adds their constant energy to the limit
    if p < params.nodes.w && (material_id[p] & INACTIVE) == 0u {
        let vm = vel[p];
        let height = pos[p].xyz - params.origin.xyz;
        e = 0.5 * vm.w * dot(vm.xyz, vm.xyz) - vm.w * dot(params.gravity_dt.xyz, height) + elastic_energy[p];
    }
    group_sums[lid] = e;
    workgroupBarrier();
    for (var half = WG / 2u; half > 0u; half = half >> 1u) {
        if lid < half {
            group_sums[lid] += group_sums[lid + half];
        }
        workgroupBarrier();
    }
    if lid == 0u {
        energy_partials[wid.y * nwg.x + wid.x] = group_sums[0];
    }
}

const CHECK_WG: u32 = 256u;
var<workgroup> check_sums: array<f32, 256>;

@compute @workgroup_size(256)
fn energy_check(@builtin(local_invocation_index) lid: u32) {
    let count = arrayLength(&energy_partials);
    var s = 0.0;
    for (var i = lid; i < count; i += CHECK_WG) {
        s += energy_partials[i];
    }
    check_sums[lid] = s;
    workgroupBarrier();
    for (var half = CHECK_WG / 2u; half > 0u; half = half >> 1u) {
        if lid < half {
            check_sums[lid] += check_sums[lid + half];
        }
        workgroupBarrier();
    }
    let total = check_sums[0];
    if lid == 0u && total > params.energy.x && atomicLoad(&stats[STAT_ENERGY_SUBSTEP]) == 0u {
        atomicStore(&stats[STAT_ENERGY_SUBSTEP], params.counts.z + 1u);
        atomicStore(&stats[STAT_ENERGY_TOTAL], bitcast<u32>(total));
    }
}
