use super::*;

/// A closed axis-aligned box as 12 triangles, wound outwards.
pub(crate) fn box_mesh(lo: [f64; 3], hi: [f64; 3]) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let v: Vec<[f64; 3]> = (0..8)
        .map(|i| [if i & 1 == 1 { hi[0] } else { lo[0] }, if i & 2 == 2 { hi[1] } else { lo[1] }, if i & 4 == 4 { hi[2] } else { lo[2] }])
        .collect();
    let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    let t = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
    (v, t)
}

fn box_sdf(x: [f64; 3], lo: [f64; 3], hi: [f64; 3]) -> f64 {
    let q: [f64; 3] = std::array::from_fn(|a| (lo[a] - x[a]).max(x[a] - hi[a]));
    let out = q.iter().map(|c| c.max(0.0).powi(2)).sum::<f64>().sqrt();
    out + q[0].max(q[1]).max(q[2]).min(0.0)
}

fn collider(v: Vec<[f64; 3]>, t: Vec<[u32; 3]>, dx: f64) -> MeshCollider {
    MeshCollider::new([0.0; 3], t, vec![v], vec![0.0], 0).unwrap().with_grid(dx)
}

/// The signed field of a closed box matches the analytic box distance within the band, to
/// the trilinear error of the half-cell lattice, and is sparse.
#[test]
fn a_closed_box_has_its_signed_distance_in_the_band() {
    let (lo, hi) = ([0.1, 0.2, 0.3], [0.5, 0.35, 0.42]);
    let (v, t) = box_mesh(lo, hi);
    let dx = 0.02;
    let m = collider(v, t, dx);
    assert!(m.closed);
    let f = m.field_at(0.0).unwrap();
    let mut seed = 7u64;
    let mut next = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut checked, mut far) = (0, 0);
    for _ in 0..20000 {
        let x: [f64; 3] = std::array::from_fn(|a| lo[a] - 0.1 + (hi[a] - lo[a] + 0.2) * next());
        let want = box_sdf(x, lo, hi);
        match f.sample(x) {
            Some((phi, _, _)) if want.abs() < (BAND_CELLS - 1.0) * dx => {
                assert!((phi - want).abs() < 0.3 * dx, "{x:?}: {phi} vs {want}");
                checked += 1;
            }
            None => {
                assert!(want.abs() > (BAND_CELLS - 1.0) * dx, "{x:?} near the surface ({want}) has no value");
                far += 1;
            }
            _ => {}
        }
    }
    assert!(checked > 1500 && far > 1000, "{checked} checked, {far} far");
    // Sparse: fewer bricks than the box's lattice holds.
    let table = f.table.len();
    assert!(f.brick_count() < table, "{} bricks of {table}", f.brick_count());
}

/// An open plane has no inside: its field is |d| − dx/2, negative in a one-cell slab on both
/// sides, and its gradient points away from the plane on each side.
#[test]
fn an_open_sheet_is_a_slab_one_cell_thick() {
    let v = vec![[0.0, 0.0, 0.5], [1.0, 0.0, 0.5], [1.0, 1.0, 0.5], [0.0, 1.0, 0.5]];
    let t = vec![[0, 1, 2], [0, 2, 3]];
    let dx = 0.05;
    let m = collider(v, t, dx);
    assert!(!m.closed);
    let f = m.field_at(0.0).unwrap();
    for (z, want_n) in [(0.52, 1.0), (0.48, -1.0)] {
        let (phi, n, _) = f.sample([0.4, 0.6, z]).unwrap();
        assert!((phi - (0.02 - 0.025)).abs() < 1e-6, "z {z}: {phi}");
        assert!((n[2] - want_n).abs() < 1e-6, "z {z}: {n:?}");
    }
    let (phi, _, _) = f.sample([0.4, 0.6, 0.57]).unwrap();
    assert!((phi - 0.045).abs() < 1e-6, "{phi}");
}

/// The build visits the band only: a mesh of ~10k triangles (a sphere) builds in time that
/// grows with its band, and the values agree with the sphere's distance.
#[test]
fn a_ten_thousand_triangle_sphere_builds_in_its_band() {
    let (n_lat, n_lon) = (71, 72);
    let r = 0.3;
    let mut v = vec![[0.0, 0.0, r], [0.0, 0.0, -r]];
    for i in 1..n_lat {
        let th = std::f64::consts::PI * i as f64 / n_lat as f64;
        for j in 0..n_lon {
            let ph = 2.0 * std::f64::consts::PI * j as f64 / n_lon as f64;
            v.push([r * th.sin() * ph.cos(), r * th.sin() * ph.sin(), r * th.cos()]);
        }
    }
    let ring = |i: u32, j: u32| 2 + (i - 1) * n_lon + j % n_lon;
    let mut t = Vec::new();
    for j in 0..n_lon {
        t.push([0, ring(1, j), ring(1, j + 1)]);
        t.push([1, ring(n_lat - 1, j + 1), ring(n_lat - 1, j)]);
        for i in 1..n_lat - 1 {
            t.push([ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)]);
            t.push([ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)]);
        }
    }
    assert!(t.len() > 10000, "{}", t.len());
    let dx = 0.01;
    let start = std::time::Instant::now();
    let m = collider(v, t.clone(), dx);
    let took = start.elapsed();
    assert!(m.closed);
    let f = m.field_at(0.0).unwrap();
    let nodes = f.brick_count() * 64;
    let lattice = f.table.len() * 64;
    eprintln!("10k-triangle sphere (r 0.3 m, dx {dx}): {} triangles, {nodes} band nodes of {lattice}, {took:?}", t.len());
    assert!((nodes as f64) < 0.5 * lattice as f64, "{nodes} of {lattice}");
    for x in [[0.31, 0.0, 0.0], [0.0, -0.285, 0.0], [0.1, 0.2, 0.19], [0.0, 0.0, 0.315]] {
        let want = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2] as f64).sqrt() - r;
        let (phi, n, _) = f.sample(x).unwrap();
        assert!((phi - want).abs() < 0.003, "{x:?}: {phi} vs {want}");
        let rl = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
        assert!((0..3).map(|a| n[a] * x[a] / rl).sum::<f64>() > 0.99, "{n:?}");
    }
}

/// A sequence interpolates vertices between frames and stores their velocity on the field.
#[test]
fn a_deforming_sequence_moves_its_field_and_carries_the_surface_velocity() {
    let (v0, t) = box_mesh([0.0; 3], [0.2; 3]);
    let v1: Vec<[f64; 3]> = v0.iter().map(|p| [p[0] + 0.1, p[1], p[2]]).collect();
    let m = MeshCollider::new([0.1; 3], t, vec![v0, v1], vec![0.0, 0.5], 0).unwrap().with_grid(0.02);
    assert!(m.is_deforming() && (m.max_vertex_speed() - 0.2).abs() < 1e-12);
    let f = m.field_at(0.25).unwrap();
    // The box's +x face sits at 0.25 halfway.
    let (phi, _, vel) = f.sample([0.26, 0.1, 0.1]).unwrap();
    assert!((phi - 0.01).abs() < 0.004, "{phi}");
    assert!((vel[0] - 0.2).abs() < 1e-6 && vel[1].abs() < 1e-9, "{vel:?}");
    let (phi, _, _) = m.field_at(1.0).unwrap().sample([0.28, 0.1, 0.1]).unwrap();
    assert!((phi + 0.02).abs() < 0.004, "held at the last frame: {phi}");
}
