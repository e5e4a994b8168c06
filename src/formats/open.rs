//! The front door: what an input file is ([`sniff`]) and its contents read ([`open`]).
//!
//! The decision is made once, here: magic bytes first (PLY, gzip/`NGSP` SPZ, GLB, zip, USD
//! crate/ASCII headers), the extension second. A PLY is a mesh when its header declares faces,
//! a point cloud when its vertices are plain `x y z` points, else splats; a glTF/GLB is splats
//! when it declares `KHR_gaussian_splatting`, else a mesh; a zip is a USDZ stage when so named,
//! else SOG. Anything else goes to the splat readers, which decide by [`super::Format::detect`].

use std::io::Read;
use std::path::Path;

use super::mesh::{self, MeshFormat};
use super::{gltf_splat, points, read_cloud_with_warnings, repair, sog, FormatError};
use crate::gaussians::Cloud;

/// How much of a file [`sniff`] reads: enough for any PLY header splatbake writes or meets.
const HEAD_BYTES: u64 = 64 * 1024;

/// What an input file is, from its first bytes and its name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    /// A splat file; [`super::Format::detect`] on its bytes picks the reader.
    Splats,
    /// A mesh file. A USD stage counts as one before it is read, whatever prims it holds.
    Mesh(MeshFormat),
    /// A plain point-cloud PLY (`x y z`, no splat properties, no faces).
    Points,
}

impl InputKind {
    /// True for mesh files (their frame is glTF's Y-up, and their colours are not splats').
    pub fn is_mesh(self) -> bool {
        matches!(self, InputKind::Mesh(_))
    }
}

/// What [`open`] read.
#[derive(Debug, Clone)]
pub enum Content {
    /// Gaussians: a splat file (repaired, see [`super::repair`]) or a USD stage of
    /// `ParticleField3DGaussianSplat` prims.
    Splats(Cloud),
    /// A world-space mesh; its reading notes are in [`Opened::warnings`], not in `Mesh::warnings`.
    Mesh(mesh::Mesh),
    /// Plain points, for `prepare` to turn into Gaussians.
    Points(points::PointCloud),
}

/// An input file as read: what it was, what it holds and what the reading noticed.
#[derive(Debug, Clone)]
pub struct Opened {
    pub kind: InputKind,
    pub content: Content,
    /// Lossy or unapplied steps of the reading, each naming what (a splat file's reader notes
    /// and repairs, a mesh's skipped extensions, a USD stage read as splats).
    pub warnings: Vec<String>,
}

/// The first bytes of a file (none when it cannot be read: the reader then says why).
fn head(path: &Path) -> Vec<u8> {
    let mut head = Vec::new();
    let read = std::fs::File::open(path).and_then(|f| f.take(HEAD_BYTES).read_to_end(&mut head));
    if read.is_err() {
        head.clear();
    }
    head
}

/// What `path` holds, decided from its first bytes, then its extension. Never fails: a file
/// that cannot be read is judged by its name, and its reader reports the error.
pub fn sniff(path: &Path) -> InputKind {
    let head = head(path);
    let ext = mesh::lowercase_extension(path);
    if head.starts_with(b"ply\n") || head.starts_with(b"ply\r\n") || ext == "ply" {
        return if points::ply_has_faces(&head) {
            InputKind::Mesh(MeshFormat::Ply)
        } else if points::is_point_cloud_header(&head) {
            InputKind::Points
        } else {
            InputKind::Splats
        };
    }
    if head.starts_with(&[0x1f, 0x8b]) || head.starts_with(b"NGSP") || super::splat4d::is_splat4d(&head) {
        return InputKind::Splats;
    }
    if gltf_splat::is_glb(&head) || ext == "glb" || ext == "gltf" {
        return match gltf_splat::file_declares_splats(path) {
            true => InputKind::Splats,
            false => InputKind::Mesh(MeshFormat::Gltf),
        };
    }
    if sog::is_zip(&head) && ext != "usdz" {
        return InputKind::Splats;
    }
    if head.starts_with(b"PXR-USDC") || head.starts_with(b"#usda") {
        return InputKind::Mesh(MeshFormat::Usd);
    }
    match MeshFormat::from_extension(path) {
        Some(format) => InputKind::Mesh(format),
        None => InputKind::Splats,
    }
}

/// Reads any input file: splats (repaired, as [`super::read_cloud`] does), a mesh or a point
/// cloud, as [`sniff`] decides. An unknown file is an [`FormatError::UnknownInput`].
pub fn open(path: &Path) -> Result<Opened, FormatError> {
    let kind = sniff(path);
    let (content, warnings) = match kind {
        InputKind::Splats => {
            let (mut cloud, mut warnings) = read_cloud_with_warnings(path).map_err(|e| match e {
                FormatError::UnknownFormat { path, extension } => FormatError::UnknownInput { path, extension },
                other => other,
            })?;
            warnings.extend(repair(&mut cloud).message());
            (Content::Splats(cloud), warnings)
        }
        InputKind::Points => (Content::Points(points::read_points(path)?), Vec::new()),
        InputKind::Mesh(MeshFormat::Usd) => match mesh::usd::load_usd_content(path)? {
            mesh::usd::UsdContent::Mesh(mut mesh) => {
                let warnings = std::mem::take(&mut mesh.warnings);
                (Content::Mesh(mesh), warnings)
            }
            mesh::usd::UsdContent::Splats(cloud) => {
                let note = format!("{}: read the stage's ParticleField3DGaussianSplat prims", path.display());
                (Content::Splats(cloud), vec![note])
            }
        },
        InputKind::Mesh(format) => {
            let mut mesh = mesh::load_mesh_as(path, format)?;
            let warnings = std::mem::take(&mut mesh.warnings);
            (Content::Mesh(mesh), warnings)
        }
    };
    Ok(Opened { kind, content, warnings })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }

    #[test]
    fn sniffing_reads_magic_first_and_the_extension_second() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let faces = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                      property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
        let points = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                       property float z\nend_header\n0 0 0\n";
        let splats = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                       property float z\nproperty float f_dc_0\nend_header\n0 0 0 0\n";
        assert_eq!(sniff(&write(d, "m.ply", faces)), InputKind::Mesh(MeshFormat::Ply));
        assert_eq!(sniff(&write(d, "p.ply", points)), InputKind::Points);
        assert_eq!(sniff(&write(d, "s.ply", splats)), InputKind::Splats);
        // Magic wins over a wrong name; a zip is SOG unless it is named as a USDZ stage.
        assert_eq!(sniff(&write(d, "p.bin", points)), InputKind::Points);
        assert_eq!(sniff(&write(d, "a.sog", b"PK\x03\x04rest")), InputKind::Splats);
        assert_eq!(sniff(&write(d, "a.usdz", b"PK\x03\x04rest")), InputKind::Mesh(MeshFormat::Usd));
        assert_eq!(sniff(&write(d, "stage.bin", b"PXR-USDC\0\0")), InputKind::Mesh(MeshFormat::Usd));
        assert_eq!(sniff(&write(d, "a.spz", b"\x1f\x8b\x08")), InputKind::Splats);
        // No magic: the extension; a missing file is judged by its name.
        assert_eq!(sniff(&write(d, "m.obj", b"v 0 0 0\n")), InputKind::Mesh(MeshFormat::Obj));
        assert_eq!(sniff(&d.join("missing.stl")), InputKind::Mesh(MeshFormat::Stl));
        assert_eq!(sniff(&d.join("missing.fbx")), InputKind::Mesh(MeshFormat::Fbx));
        assert!(!sniff(&d.join("missing.splat")).is_mesh());
    }

    #[test]
    fn open_returns_points_and_refuses_unknown_files_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let points = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
                       property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
                       end_header\n0 0 0 255 0 0\n1 0 0 0 255 0\n";
        let opened = open(&write(d, "p.ply", points)).unwrap();
        let Content::Points(p) = opened.content else { panic!("not points: {:?}", opened.kind) };
        assert_eq!(p.positions, vec![[0.0; 3], [1.0, 0.0, 0.0]]);
        assert_eq!(p.colors, Some(vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]));
        let unknown = write(d, "points.xyz", b"0 0 0\n");
        let e = open(&unknown).unwrap_err();
        assert!(matches!(e, FormatError::UnknownInput { .. }), "{e}");
        let message = e.to_string();
        assert!(message.contains("points.xyz") && message.contains("unknown splat format"), "{message}");
        assert!(message.contains(".obj"), "{message}");
        let fbx = write(d, "model.fbx", b"Kaydara FBX Binary  \0");
        assert!(matches!(open(&fbx), Err(FormatError::UnsupportedFormat { .. })));
    }
}
