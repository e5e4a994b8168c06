//! The per-particle MLS-MPM transfer kernels: quadratic B-spline weights, the P2G scatter into a
//! block's 6³ buffer and the G2P gather from it, one particle at a time.
//!
//! The solver runs [`super::cell_lanes`], eight particles of a cell at a time; these kernels are
//! its reference, kept for the tests (the lane gather must match [`gather`] bit for bit, the lane
//! scatter [`scatter`] to rounding). Nodes are `[f32; 4]` = (mass, three momentum or velocity
//! components).

#[cfg(test)]
use nalgebra::{Matrix3, Vector3};

/// Nodes per axis of a particle block's private buffer (the block's 4 plus the stencil's 2).
pub const LOCAL: usize = 6;
pub const LOCAL3: usize = LOCAL * LOCAL * LOCAL;

/// Base node (lowest stencil node) of a particle, in domain-relative node coordinates.
#[cfg(test)]
#[inline(always)]
pub fn base_node(x: &[f32; 3], origin: &[f32; 3], inv_dx: f32) -> [i32; 3] {
    std::array::from_fn(|a| floor_i32((x[a] - origin[a]) * inv_dx - 0.5))
}

/// `v.floor() as i32` without the libm call baseline x86-64 makes for `floor`: truncate, then
/// step down where truncation rounded up. Equal for every input (NaN → 0, saturating at the ends;
/// where |v| ≥ 2²³, v is an integer and `t as f32 == v`).
#[cfg(test)]
#[inline(always)]
pub fn floor_i32(v: f32) -> i32 {
    let t = v as i32;
    t.saturating_sub((v < t as f32) as i32)
}

/// Quadratic B-spline weights and the particle's fractional offset from its base node.
#[cfg(test)]
#[inline(always)]
pub fn weights(x: &[f32; 3], origin: &[f32; 3], inv_dx: f32, base: &[i32; 3]) -> ([[f32; 3]; 3], [f32; 3]) {
    let mut w = [[0.0; 3]; 3];
    let mut fx = [0.0; 3];
    for a in 0..3 {
        let f = (x[a] - origin[a]) * inv_dx - base[a] as f32;
        fx[a] = f;
        w[a] = [0.5 * (1.5 - f) * (1.5 - f), 0.75 - (f - 1.0) * (f - 1.0), 0.5 * (f - 0.5) * (f - 0.5)];
    }
    (w, fx)
}

/// Scatters one particle's mass and momentum (APIC + MLS stress term) into a 6³ buffer.
///
/// The node value w·(m v + A (x_i − x_p)) is affine in the node's offset (a, b, c), so it is built
/// incrementally, q + A₀a + A₁b + A₂c with q = m v − A fx dx and A_k = A's column k · dx, instead
/// of a 3×3 product per node. The mass rides in lane 0 with zero affine columns: m + 0·a = m.
#[cfg(test)]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn scatter(
    local: &mut [[f32; 4]; LOCAL3],
    w: &[[f32; 3]; 3],
    fx: &[f32; 3],
    off: [usize; 3],
    dx: f32,
    m: f32,
    mv: &Vector3<f32>,
    affine: &Matrix3<f32>,
) {
    let q = mv - affine * Vector3::new(fx[0] * dx, fx[1] * dx, fx[2] * dx);
    let ad = affine * dx;
    let col = |k: usize| [0.0, ad[(0, k)], ad[(1, k)], ad[(2, k)]];
    let (a0, a1, a2) = (col(0), col(1), col(2));
    let q = [m, q.x, q.y, q.z];
    for a in 0..3 {
        let fa = a as f32;
        let qa: [f32; 4] = std::array::from_fn(|k| q[k] + a0[k] * fa);
        for b in 0..3 {
            let fb = b as f32;
            let qab: [f32; 4] = std::array::from_fn(|k| qa[k] + a1[k] * fb);
            let wab = w[0][a] * w[1][b];
            let row = ((off[0] + a) * LOCAL + off[1] + b) * LOCAL + off[2];
            let nodes = &mut local[row..row + 3];
            for (cz, n) in nodes.iter_mut().enumerate() {
                let fc = cz as f32;
                let wt = wab * w[2][cz];
                for k in 0..4 {
                    n[k] += wt * (qab[k] + a2[k] * fc);
                }
            }
        }
    }
}

/// Gathers a particle's APIC velocity and affine matrix from a block's 6³ nodes (lanes 1..3 of
/// each node hold its velocity; lane 0 is carried along and dropped).
///
/// C = 4/dx² Σ w v_i (x_i − x_p)ᵀ with x_i − x_p = ((a, b, c) − fx) dx is computed from the
/// weighted sums Σ w v_i and Σ w v_i (a, b, c)ᵀ, accumulated axis by axis (the weights are
/// separable), instead of an outer product per node.
#[cfg(test)]
#[inline(always)]
pub fn gather(
    vel: &[[f32; 4]; LOCAL3],
    w: &[[f32; 3]; 3],
    fx: &[f32; 3],
    off: [usize; 3],
    dx: f32,
) -> ([f32; 3], [f32; 9]) {
    let mut v = [0.0f32; 4];
    // s[k][r] = Σ w v_r · offset_k.
    let mut s = [[0.0f32; 4]; 3];
    let (w0, w1, w2) = (w[2][0], w[2][1], w[2][2]);
    for a in 0..3 {
        let mut ra = [0.0f32; 4];
        let mut rb = [0.0f32; 4];
        let mut rc = [0.0f32; 4];
        for b in 0..3 {
            let row = ((off[0] + a) * LOCAL + off[1] + b) * LOCAL + off[2];
            let (g0, g1, g2) = (vel[row], vel[row + 1], vel[row + 2]);
            let r0: [f32; 4] = std::array::from_fn(|r| w0 * g0[r] + w1 * g1[r] + w2 * g2[r]);
            let r1: [f32; 4] = std::array::from_fn(|r| w1 * g1[r] + 2.0 * w2 * g2[r]);
            let wb = w[1][b];
            let fb = b as f32;
            for r in 0..4 {
                ra[r] += wb * r0[r];
                rb[r] += fb * wb * r0[r];
                rc[r] += wb * r1[r];
            }
        }
        let wa = w[0][a];
        let fa = a as f32;
        for r in 0..4 {
            v[r] += wa * ra[r];
            s[0][r] += fa * wa * ra[r];
            s[1][r] += wa * rb[r];
            s[2][r] += wa * rc[r];
        }
    }
    let apic = 4.0 / dx;
    let c = std::array::from_fn(|e| {
        let (r, k) = (e / 3 + 1, e % 3);
        apic * (s[k][r] - v[r] * fx[k])
    });
    ([v[1], v[2], v[3]], c)
}

#[cfg(test)]
mod tests {
    #[test]
    fn floor_i32_is_floor_as_i32() {
        let mut vals = vec![0.0f32, -0.0, 0.5, -0.5, 1.0, -1.0, 2.5, -2.5, 1e-30, -1e-30, 8388607.5, -8388607.5];
        vals.extend([16777217.0, -16777217.0, 3e9, -3e9, f32::MAX, f32::MIN, f32::INFINITY, f32::NEG_INFINITY]);
        vals.extend([f32::NAN, 2147483520.0, -2147483648.0, -2147483904.0]);
        vals.extend((0..20000).map(|i| (i as f32 - 10000.0) * 0.013_7));
        for v in vals {
            assert_eq!(super::floor_i32(v), v.floor() as i32, "{v}");
        }
    }
}
