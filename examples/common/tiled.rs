//! Shared by the render benchmarks: a real capture tiled up to a splat count.

use splatbake::gaussians::Cloud;

/// A real capture tiled on a square grid (copies `spacing` apart in x and y) up to `n` Gaussians.
pub fn tiled(path: &str, n: usize) -> anyhow::Result<(Cloud, Vec<u32>)> {
    let one = splatbake::formats::read_cloud(std::path::Path::new(path))?;
    let (lo, hi) = one.bounds().ok_or_else(|| anyhow::anyhow!("{path}: empty"))?;
    let spacing = 1.1 * (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let copies = n.div_ceil(one.len());
    let side = (copies as f32).sqrt().ceil() as usize;
    let mut c = Cloud::with_capacity(n, one.sh_degree);
    let mut objects = Vec::with_capacity(n);
    'outer: for k in 0..copies {
        let offset = [(k % side) as f32 * spacing - 0.5 * side as f32 * spacing, (k / side) as f32 * spacing, 0.0];
        for i in 0..one.len() {
            if c.len() == n {
                break 'outer;
            }
            c.push_from(&one, i);
            if let Some(p) = c.positions.last_mut() {
                for a in 0..3 {
                    p[a] += offset[a] - lo[a];
                }
            }
            objects.push(k as u32);
        }
    }
    Ok((c, objects))
}
