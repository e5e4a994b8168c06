//! `external:CMD`: any command-line inpainter (a diffusion model, OpenCV) through files.
//!
//! Protocol (docs/prepare.md): splatbake writes, into a fresh directory, `NNNN_image.png`
//! (8-bit sRGB RGB), `NNNN_mask.png` (8-bit grey, 255 = paint here) for every slice and a
//! `manifest.json`:
//! `{"prompt": "...", "strength": 0.1, "slices": [{"image": "...", "mask": "...", "output": "..."}]}`
//! (absolute paths), then runs `sh -c 'CMD "$@"' splatbake-inpaint /dir/manifest.json`. The
//! command writes each `output` PNG (same size, RGB) and exits 0. Unmasked pixels are ignored.

use std::path::Path;
use std::process::Command;

use super::{Inpainter, Slice};
use crate::prepare::AssetError;

pub struct External {
    command: String,
}

impl External {
    pub fn new(command: &str) -> Self {
        Self { command: command.trim().to_string() }
    }

    fn error(&self, message: impl Into<String>) -> AssetError {
        AssetError::Inpaint { inpainter: format!("external:{}", self.command), message: message.into() }
    }
}

impl Inpainter for External {
    fn name(&self) -> String {
        format!("external:{}", self.command)
    }

    fn inpaint(&mut self, slices: &[Slice], prompt: &str, strength: f32) -> Result<Vec<Vec<[f32; 3]>>, AssetError> {
        let dir =
            tempfile::Builder::new().prefix("splatbake-inpaint-").tempdir().map_err(|e| self.error(e.to_string()))?;
        let mut entries = Vec::new();
        for (n, s) in slices.iter().enumerate() {
            let image = dir.path().join(format!("{n:04}_image.png"));
            let mask = dir.path().join(format!("{n:04}_mask.png"));
            let output = dir.path().join(format!("{n:04}_out.png"));
            // Slices hold display-referred SH colours already: quantise, do not encode again.
            let rgb: Vec<u8> = s.rgb.iter().flat_map(|c| c.map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)).collect();
            image::save_buffer(&image, &rgb, s.width, s.height, image::ExtendedColorType::Rgb8)
                .map_err(|e| self.error(format!("writing {}: {e}", image.display())))?;
            let m: Vec<u8> = s.mask.iter().map(|&b| if b { 255 } else { 0 }).collect();
            image::save_buffer(&mask, &m, s.width, s.height, image::ExtendedColorType::L8)
                .map_err(|e| self.error(format!("writing {}: {e}", mask.display())))?;
            entries.push(serde_json::json!({"image": image, "mask": mask, "output": output}));
        }
        let manifest = dir.path().join("manifest.json");
        let json = serde_json::json!({"prompt": prompt, "strength": strength, "slices": entries});
        std::fs::write(&manifest, json.to_string()).map_err(|e| self.error(e.to_string()))?;
        let out = Command::new("sh")
            .arg("-c")
            .arg(format!("{} \"$@\"", self.command))
            .arg("splatbake-inpaint")
            .arg(&manifest)
            .output()
            .map_err(|e| self.error(format!("could not start: {e}")))?;
        if !out.status.success() {
            let stderr = String::from_utf8_lossy(&out.stderr);
            let tail: String =
                stderr.lines().rev().take(5).collect::<Vec<_>>().into_iter().rev().collect::<Vec<_>>().join("\n");
            return Err(self.error(format!("exited with {}: {tail}", out.status)));
        }
        slices
            .iter()
            .enumerate()
            .map(|(n, s)| self.read_output(&dir.path().join(format!("{n:04}_out.png")), s))
            .collect()
    }
}

impl External {
    fn read_output(&self, path: &Path, s: &Slice) -> Result<Vec<[f32; 3]>, AssetError> {
        let img = crate::formats::side_files::read_picture(path).map_err(|e| self.error(format!("output {e}")))?;
        if img.width != s.width || img.height != s.height {
            return Err(self.error(format!(
                "output {} is {}×{}, expected {}×{}",
                path.display(),
                img.width,
                img.height,
                s.width,
                s.height
            )));
        }
        Ok(img.rgb)
    }
}
