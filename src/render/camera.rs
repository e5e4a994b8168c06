//! Pinhole and orthographic cameras in the OpenCV convention (camera x right, y down, z forward),
//! so the perspective Jacobian of the EWA projection has its textbook form.

use crate::scene;

use super::RenderError;

/// How camera-space points map to pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// Focal lengths in pixels.
    Perspective { fx: f32, fy: f32 },
    /// Pixels per metre.
    Orthographic { pixels_per_metre: f32 },
}

/// A camera: pose, projection, image size and near/far clipping planes (by camera-space depth of
/// a Gaussian's centre, so a slice view shows only what lies behind a cut plane).
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub position: [f32; 3],
    /// World → camera rotation; rows are the camera's right, down and forward axes.
    pub rotation: [[f32; 3]; 3],
    pub projection: Projection,
    pub width: u32,
    pub height: u32,
    pub near: f32,
    pub far: f32,
}

/// The world axis a slice view looks along.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

pub(crate) fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
pub(crate) fn norm(a: [f32; 3]) -> f32 {
    dot(a, a).sqrt()
}
pub(crate) fn normalize(a: [f32; 3]) -> Option<[f32; 3]> {
    let n = norm(a);
    (n.is_finite() && n > 1e-12).then(|| [a[0] / n, a[1] / n, a[2] / n])
}

fn finite3(v: [f32; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// World → camera rotation looking from `position` at `target` with `up` pointing up in the image.
fn look_rotation(position: [f32; 3], target: [f32; 3], up: [f32; 3]) -> Result<[[f32; 3]; 3], RenderError> {
    if !finite3(position) || !finite3(target) || !finite3(up) {
        return Err(RenderError::Camera("position, target and up must be finite".into()));
    }
    let forward = normalize(sub(target, position))
        .ok_or_else(|| RenderError::Camera("camera position and look_at coincide".into()))?;
    let right = normalize(cross(forward, up))
        .ok_or_else(|| RenderError::Camera("camera `up` is parallel to the view direction".into()))?;
    let down = cross(forward, right);
    Ok([right, down, forward])
}

impl Camera {
    /// A perspective camera with a vertical field of view in degrees.
    pub fn perspective(
        position: [f32; 3],
        target: [f32; 3],
        up: [f32; 3],
        fov_y_deg: f32,
        width: u32,
        height: u32,
    ) -> Result<Camera, RenderError> {
        check_size(width, height)?;
        if !(fov_y_deg > 0.0 && fov_y_deg < 179.0) {
            return Err(RenderError::Camera(format!("fov_deg {fov_y_deg} is outside (0, 179)")));
        }
        let f = 0.5 * height as f32 / (0.5 * fov_y_deg.to_radians()).tan();
        Ok(Camera {
            position,
            rotation: look_rotation(position, target, up)?,
            projection: Projection::Perspective { fx: f, fy: f },
            width,
            height,
            near: 0.01,
            far: f32::INFINITY,
        })
    }

    /// An orthographic camera whose view is `view_height` metres tall.
    pub fn orthographic(
        position: [f32; 3],
        target: [f32; 3],
        up: [f32; 3],
        view_height: f32,
        width: u32,
        height: u32,
    ) -> Result<Camera, RenderError> {
        check_size(width, height)?;
        if !(view_height > 0.0 && view_height.is_finite()) {
            return Err(RenderError::Camera(format!("ortho_height {view_height} must be positive")));
        }
        Ok(Camera {
            position,
            rotation: look_rotation(position, target, up)?,
            projection: Projection::Orthographic { pixels_per_metre: height as f32 / view_height },
            width,
            height,
            near: f32::NEG_INFINITY,
            far: f32::INFINITY,
        })
    }

    /// The camera of a scene file (at its first keyframe when it has a path).
    pub fn from_scene(cam: &scene::Camera) -> Result<Camera, RenderError> {
        Camera::from_scene_at(cam, f32::NEG_INFINITY)
    }

    /// The camera of a scene file at time `t` (seconds): its path's interpolated position and
    /// look-at, else its fixed pose.
    pub fn from_scene_at(cam: &scene::Camera, t: f32) -> Result<Camera, RenderError> {
        let mut cam = cam.clone();
        if let Some((position, look_at)) = cam.path.as_ref().and_then(|p| p.at(t)) {
            cam.position = position;
            cam.look_at = look_at;
        }
        let cam = &cam;
        match cam.projection {
            scene::Projection::Perspective => {
                Camera::perspective(cam.position, cam.look_at, cam.up, cam.fov_deg, cam.width, cam.height)
            }
            scene::Projection::Orthographic => {
                let h = cam.ortho_height.ok_or_else(|| {
                    RenderError::Camera("camera.ortho_height is required for an orthographic camera".into())
                })?;
                Camera::orthographic(cam.position, cam.look_at, cam.up, h, cam.width, cam.height)
            }
        }
    }

    /// An axis-aligned orthographic slice: looks along `+axis` (or `-axis` when `!towards_positive`)
    /// and shows only Gaussians whose centres lie beyond the cut plane `axis = cut`, framing the
    /// box `[bounds_min, bounds_max]` with `pixels_per_metre` resolution. Used for interior-texture
    /// slices: the near plane is the cut, so everything in front of it is clipped away.
    pub fn ortho_slice(
        axis: Axis,
        cut: f32,
        towards_positive: bool,
        bounds_min: [f32; 3],
        bounds_max: [f32; 3],
        pixels_per_metre: f32,
    ) -> Result<Camera, RenderError> {
        if !(pixels_per_metre > 0.0 && pixels_per_metre.is_finite()) || !cut.is_finite() {
            return Err(RenderError::Camera("slice resolution and cut must be positive and finite".into()));
        }
        let a = axis.index();
        let sign = if towards_positive { 1.0 } else { -1.0 };
        let mut forward = [0.0; 3];
        forward[a] = sign;
        // Image "up" is +Z unless we look along Z, where it is +Y.
        let up = if axis == Axis::Z { [0.0, 1.0, 0.0] } else { [0.0, 0.0, 1.0] };
        let (u, v) = match axis {
            Axis::X => (1, 2),
            Axis::Y => (0, 2),
            Axis::Z => (0, 1),
        };
        let extent_u = (bounds_max[u] - bounds_min[u]).max(1e-6);
        let extent_v = (bounds_max[v] - bounds_min[v]).max(1e-6);
        let width = ((extent_u * pixels_per_metre).ceil() as u32).max(1);
        let height = ((extent_v * pixels_per_metre).ceil() as u32).max(1);
        check_size(width, height)?;
        let mut position = [0.0; 3];
        position[u] = 0.5 * (bounds_min[u] + bounds_max[u]);
        position[v] = 0.5 * (bounds_min[v] + bounds_max[v]);
        position[a] = cut;
        let target = [position[0] + forward[0], position[1] + forward[1], position[2] + forward[2]];
        Ok(Camera {
            position,
            rotation: look_rotation(position, target, up)?,
            projection: Projection::Orthographic { pixels_per_metre },
            width,
            height,
            near: 0.0,
            far: f32::INFINITY,
        })
    }

    /// World point → camera space (x right, y down, z forward).
    pub fn to_camera(&self, p: [f32; 3]) -> [f32; 3] {
        let d = sub(p, self.position);
        [dot(self.rotation[0], d), dot(self.rotation[1], d), dot(self.rotation[2], d)]
    }

    /// Camera space → pixel coordinates (pixel `(i, j)` covers `[i, i+1) × [j, j+1)`).
    pub fn project(&self, t: [f32; 3]) -> [f32; 2] {
        let (cx, cy) = (0.5 * self.width as f32, 0.5 * self.height as f32);
        match self.projection {
            Projection::Perspective { fx, fy } => [fx * t[0] / t[2] + cx, fy * t[1] / t[2] + cy],
            Projection::Orthographic { pixels_per_metre: s } => [s * t[0] + cx, s * t[1] + cy],
        }
    }

    /// Unit direction from the camera to a world point, the SH view direction.
    pub fn view_direction(&self, p: [f32; 3]) -> [f32; 3] {
        match self.projection {
            Projection::Perspective { .. } => normalize(sub(p, self.position)).unwrap_or(self.rotation[2]),
            Projection::Orthographic { .. } => self.rotation[2],
        }
    }

    pub fn forward(&self) -> [f32; 3] {
        self.rotation[2]
    }

    /// The 4×4 world → camera matrix (row-major, OpenCV axes: x right, y down, z forward).
    pub fn world_to_camera(&self) -> [[f32; 4]; 4] {
        let r = self.rotation;
        let t = [0, 1, 2].map(|i| -dot(r[i], self.position));
        [
            [r[0][0], r[0][1], r[0][2], t[0]],
            [r[1][0], r[1][1], r[1][2], t[1]],
            [r[2][0], r[2][1], r[2][2], t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// The camera as `camera.json` records it for a compositor: intrinsics (pixels, principal
    /// point, the pixel `(i, j)` covering `[i, i+1) × [j, j+1)`), world → camera (OpenCV axes)
    /// and its inverse, the frame and its time in seconds. `u = fx·x/z + cx`, `v = fy·y/z + cy`
    /// (orthographic: `u = s·x + cx`).
    pub fn export(&self, frame: u32, time: f64) -> serde_json::Value {
        let (cx, cy) = (0.5 * self.width as f32, 0.5 * self.height as f32);
        let intrinsics = match self.projection {
            Projection::Perspective { fx, fy } => serde_json::json!({
                "projection": "perspective", "fx": fx, "fy": fy, "cx": cx, "cy": cy,
                "fov_y_deg": (2.0 * (0.5 * self.height as f32 / fy).atan()).to_degrees(),
            }),
            Projection::Orthographic { pixels_per_metre } => serde_json::json!({
                "projection": "orthographic", "pixels_per_metre": pixels_per_metre, "cx": cx, "cy": cy,
            }),
        };
        let r = self.rotation;
        let camera_to_world = [
            [r[0][0], r[1][0], r[2][0], self.position[0]],
            [r[0][1], r[1][1], r[2][1], self.position[1]],
            [r[0][2], r[1][2], r[2][2], self.position[2]],
            [0.0, 0.0, 0.0, 1.0],
        ];
        serde_json::json!({
            "frame": frame,
            "time": time,
            "width": self.width,
            "height": self.height,
            "intrinsics": intrinsics,
            "axes": "opencv: x right, y down, z forward",
            "world_to_camera": self.world_to_camera(),
            "camera_to_world": camera_to_world,
            "near": if self.near.is_finite() { Some(self.near) } else { None },
        })
    }
}

/// Images up to 16k a side; larger sizes are almost always a typo and would exhaust memory.
pub const MAX_IMAGE_SIDE: u32 = 16_384;

fn check_size(width: u32, height: u32) -> Result<(), RenderError> {
    if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(RenderError::Camera(format!("image size {width}x{height} is outside 1..={MAX_IMAGE_SIDE}")));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_target_projects_to_image_centre() {
        let cam = Camera::perspective([3.0, -2.0, 1.0], [0.0, 0.0, 0.5], [0.0, 0.0, 1.0], 40.0, 640, 480).unwrap();
        let t = cam.to_camera([0.0, 0.0, 0.5]);
        let px = cam.project(t);
        assert!((px[0] - 320.0).abs() < 1e-3 && (px[1] - 240.0).abs() < 1e-3, "{px:?}");
        // A point above the target appears above the centre (smaller y).
        let up = cam.project(cam.to_camera([0.0, 0.0, 1.0]));
        assert!(up[1] < 240.0);
    }

    #[test]
    fn field_of_view_spans_the_image_height() {
        let cam = Camera::perspective([0.0, -5.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 90.0, 100, 100).unwrap();
        // At 90° vertical fov a point at 45° elevation lands on the top edge.
        let top = cam.project(cam.to_camera([0.0, 0.0, 5.0]));
        assert!(top[1].abs() < 1e-3, "{top:?}");
    }

    #[test]
    fn slice_clips_in_front_of_the_cut() {
        let cam = Camera::ortho_slice(Axis::X, 0.2, true, [-1.0; 3], [1.0; 3], 50.0).unwrap();
        assert_eq!((cam.width, cam.height), (100, 100));
        assert!(cam.to_camera([0.1, 0.0, 0.0])[2] < cam.near);
        assert!(cam.to_camera([0.3, 0.0, 0.0])[2] > cam.near);
    }

    #[test]
    fn bad_cameras_are_errors() {
        assert!(Camera::perspective([0.0; 3], [0.0; 3], [0.0, 0.0, 1.0], 40.0, 10, 10).is_err());
        assert!(Camera::perspective([0.0; 3], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], 40.0, 10, 10).is_err());
        assert!(Camera::perspective([0.0; 3], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], 40.0, 0, 10).is_err());
    }
}
