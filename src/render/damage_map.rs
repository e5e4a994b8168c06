//! Figure 4's damage map: Gaussians coloured by their plastic state α (the `nacc_alpha` column a bake
//! writes into every PLY frame) on a heat scale, dark blue at `lo` through cyan and yellow to
//! red at `hi`. α rises from α0 as NACC softens; at α ≥ 0 no cohesion is left.

use crate::gaussians::{color::dc_from_linear, Cloud, ALPHA_ATTRIBUTE};

use super::RenderError;

/// Heat-scale stops (linear RGB) at t = 0, ¼, ½, ¾, 1.
const STOPS: [[f32; 3]; 5] =
    [[0.01, 0.01, 0.25], [0.0, 0.35, 0.9], [0.1, 0.85, 0.85], [0.95, 0.85, 0.05], [0.85, 0.02, 0.01]];

/// Linear RGB of the heat scale at `t` (clamped to [0, 1]).
pub fn heat(t: f32) -> [f32; 3] {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let x = t * (STOPS.len() - 1) as f32;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f32;
    std::array::from_fn(|k| STOPS[i][k] + (STOPS[i + 1][k] - STOPS[i][k]) * f)
}

/// The cloud's `nacc_alpha` column; an error naming the column when the cloud has none.
pub fn alpha_of(cloud: &Cloud) -> Result<&[f32], RenderError> {
    cloud.extras.iter().find(|e| e.name == ALPHA_ATTRIBUTE).map(|e| e.values.as_slice()).ok_or_else(|| {
        RenderError::Relight(format!(
            "--color-by alpha: the splats have no `{ALPHA_ATTRIBUTE}` column (bake frames carry it; captures do not)"
        ))
    })
}

/// Linear grey for Gaussians whose material has no damage state (a rigid core, an elastic jelly).
pub const NO_DAMAGE_GREY: [f32; 3] = [0.18, 0.18, 0.18];

/// Replaces every Gaussian's colour by the heat scale of its α over `[lo, hi]`; the
/// view-dependent SH bands are cleared so the map reads the same from every side. With `nacc`
/// (per material id: does it have NACC's α?), the other materials' Gaussians are drawn in
/// [`NO_DAMAGE_GREY`]: their column holds 0, which would read as "no cohesion left".
pub fn color_by_alpha(cloud: &mut Cloud, lo: f32, hi: f32, nacc: Option<&[bool]>) -> Result<(), RenderError> {
    let span = (hi - lo).max(1e-9);
    let has_damage = |m: u32| nacc.is_none_or(|n| n.get(m as usize).copied().unwrap_or(false));
    let colours: Vec<[f32; 3]> = alpha_of(cloud)?
        .iter()
        .zip(&cloud.material_ids)
        .map(|(&a, &m)| dc_from_linear(if has_damage(m) { heat((a - lo) / span) } else { NO_DAMAGE_GREY }))
        .collect();
    cloud.sh_dc = colours;
    cloud.sh_rest.iter_mut().for_each(|c| *c = 0.0);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gaussians::ExtraAttribute;

    #[test]
    fn the_heat_scale_runs_blue_to_red_and_a_cloud_without_alpha_is_refused() {
        let (cold, hot) = (heat(0.0), heat(1.0));
        assert!(cold[2] > cold[0] && hot[0] > 0.8 && hot[2] < 0.05, "{cold:?} {hot:?}");
        assert_eq!(heat(-3.0), cold);
        assert_eq!(heat(f32::NAN), cold);
        let mut cloud = Cloud::with_capacity(2, 0);
        for x in [0.0, 1.0] {
            cloud.positions.push([x, 0.0, 0.0]);
            cloud.scales.push([0.1; 3]);
            cloud.rotations.push([1.0, 0.0, 0.0, 0.0]);
            cloud.opacities.push(0.9);
            cloud.sh_dc.push([0.0; 3]);
            cloud.material_ids.push(0);
            cloud.interior.push(false);
        }
        let e = color_by_alpha(&mut cloud.clone(), -0.5, 0.0, None).unwrap_err().to_string();
        assert!(e.contains("alpha"), "{e}");
        cloud.extras.push(ExtraAttribute { name: ALPHA_ATTRIBUTE.into(), values: vec![-0.5, 0.0] });
        let mut masked = cloud.clone();
        color_by_alpha(&mut cloud, -0.5, 0.0, None).unwrap();
        assert_eq!(cloud.sh_dc[0], dc_from_linear(cold));
        assert_eq!(cloud.sh_dc[1], dc_from_linear(hot));
        // The second Gaussian's material is rigid: its 0 is no damage, so it is grey.
        masked.material_ids[1] = 1;
        color_by_alpha(&mut masked, -0.5, 0.0, Some(&[true, false])).unwrap();
        assert_eq!(masked.sh_dc[0], dc_from_linear(cold));
        assert_eq!(masked.sh_dc[1], dc_from_linear(NO_DAMAGE_GREY));
    }
}
