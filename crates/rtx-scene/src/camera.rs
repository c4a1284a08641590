//! The camera of a scene file or of a `camera.json` (the convention of `../shared/scenes`).

use serde::Deserialize;
use std::path::Path;

#[derive(Clone, Copy, Debug)]
pub struct Camera {
    pub eye: [f64; 3],
    pub look_at: [f64; 3],
    pub up: [f64; 3],
    pub fov_y_deg: f64,
}

impl Camera {
    /// (forward, right, up'): `normalize(look_at - eye)`, `normalize(forward x up)` and
    /// `right x forward`, the convention of `../shared/scenes`.
    pub fn frame(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let norm = |a: [f64; 3]| {
            let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            a.map(|x| x / l)
        };
        let fwd = norm(sub(self.look_at, self.eye));
        let right = norm(cross(fwd, self.up));
        (fwd, right, cross(right, fwd))
    }

    /// Whether [`Camera::frame`] is defined: finite coordinates, `look_at` apart from `eye`
    /// and `up` not along the view. Otherwise every primary ray would be NaN (and hit
    /// nothing). The error names the key at fault.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        for (key, v) in [
            ("camera.eye", self.eye),
            ("camera.look_at", self.look_at),
            ("camera.up", self.up),
        ] {
            if v.iter().any(|x| !x.is_finite()) {
                return Err((key, format!("expected finite coordinates, found {v:?}")));
            }
        }
        let (fwd, right, _) = self.frame();
        if fwd.iter().chain(&right).any(|x| !x.is_finite()) {
            let (key, msg) = if self.look_at == self.eye {
                (
                    "camera.look_at",
                    "equals camera.eye, so there is no view direction",
                )
            } else if fwd.iter().any(|x| !x.is_finite()) {
                (
                    "camera.look_at",
                    "is too close to camera.eye for a view direction",
                )
            } else {
                (
                    "camera.up",
                    "is zero or along the view direction (look_at - eye)",
                )
            };
            return Err((key, msg.to_string()));
        }
        Ok(())
    }
}

/// Reads a `camera.json` of `../shared/scenes` (eye, look_at, up, fov_y_deg).
pub fn read_camera(path: &Path) -> Result<Camera, String> {
    #[derive(Deserialize)]
    struct Json {
        eye: [f64; 3],
        look_at: [f64; 3],
        up: [f64; 3],
        fov_y_deg: f64,
    }
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let j: Json = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(Camera {
        eye: j.eye,
        look_at: j.look_at,
        up: j.up,
        fov_y_deg: j.fov_y_deg,
    })
}
