// Once per frame: the polar rotation of each particle's F as a quaternion, for the bake's
// SH rotation and covariance update.

//#include "common.wgsl"
//#include "svd3.wgsl"

@compute @workgroup_size(64)
fn polar_quaternions(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let p = thread_index(wid, nwg, lid);
    if p >= params.nodes.w {
        return;
    }
    rotation[p] = quat_from_rotation(polar_rotation(load_mat3(p, 0u)));
}
