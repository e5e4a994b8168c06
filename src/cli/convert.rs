use std::path::PathBuf;

use anyhow::Result;

use splatbake::formats::{self, ply, spz, WriteOptions};
use splatbake::report::progress::{Progress, ProgressMode};

/// Convert a splat file, a point-cloud PLY or a mesh (glTF/GLB, OBJ, STL, PLY with faces, USD/USDZ)
/// to a splat format, chosen by the output's extension; optionally filled, interior-textured and
/// segmented (sim-ready).
#[derive(clap::Args)]
#[command(after_help = "Formats: .ply (INRIA 3DGS), .spz (Niantic, v2/v3 gzip or v4 zstd), .splat (antimatter15, \
                  SH degree 0 only), .glb/.gltf (KHR_gaussian_splatting), .sog or DIR/meta.json (PlayCanvas SOG). \
                  Reading also accepts PlayCanvas compressed .ply, and a bake's .splat4d (--frame K picks the frame).\n\
                  NaN/Inf Gaussians are dropped and zero quaternions set to the identity, with a warning.\n\n\
                  Examples:\n  splatbake convert capture.ply -o capture.spz\n  \
                  splatbake convert capture.ply -o capture.glb\n  \
                  splatbake convert capture.ply -o capture.sog\n  \
                  splatbake convert scene.spz -o scene.ply --ply-encoding ascii\n  \
                  splatbake convert out/bake.splat4d --frame 12 -o frame_12.ply\n  \
                  splatbake convert guitar.compressed.ply -o guitar.splat\n  \
                  splatbake convert cat.glb -o cat.ply --fill --texture propagate\n  \
                  splatbake convert melon.glb -o melon.ply --fill --texture procedural:watermelon \
                  --segment fixtures/watermelon_segments.toml")]
pub struct Args {
    /// The splat, point-cloud or mesh file to read.
    pub input: PathBuf,
    /// The file to write (format by extension); written atomically.
    #[arg(short, long)]
    pub output: PathBuf,
    /// The bake frame to extract from a `.splat4d` (its `ply/frame_NNNN.ply` number; default:
    /// its first frame). A usage error on any other input.
    #[arg(long, value_name = "K")]
    pub frame: Option<u32>,
    #[command(flatten)]
    pub write: WriteArgs,
    #[command(flatten)]
    pub prepare: PrepareArgs,
}

/// Making a sim-ready cloud (meshes always go through here): fill, interior texture, segments.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct PrepareArgs {
    /// Fill the interior with Gaussians (meshes: winding numbers; captures: density + flood fill).
    #[arg(long)]
    pub fill: bool,
    /// Interior texture: propagate, exemplar (patch synthesis from the surface colours),
    /// exemplar:IMAGE (from a texture image), procedural:<watermelon|kiwi|cake|bread|pumpkin|
    /// dragonfruit|pineapple>, or external:CMD (see docs/prepare.md for the inpainter protocol).
    /// Needs --fill.
    #[arg(long, value_name = "METHOD")]
    pub texture: Option<String>,
    /// Prompt passed to an external inpainter.
    #[arg(long)]
    pub prompt: Option<String>,
    /// Segmentation rules (materials, default, [[segments]]), e.g. fixtures/watermelon_segments.toml.
    #[arg(long, value_name = "RULES.toml")]
    pub segment: Option<PathBuf>,
    /// Interior spacing in metres (default: longest extent / 48).
    #[arg(long)]
    pub dx: Option<f32>,
    /// Mesh surface sample spacing in metres (default: about 50k surface Gaussians).
    #[arg(long)]
    pub spacing: Option<f32>,
    /// Boundary density threshold τ_d for capture fills (default 0.3).
    #[arg(long)]
    pub tau_d: Option<f32>,
    /// Opacity-refinement steps after a capture fill (paper §3.1.1; 0 turns it off). Stops
    /// earlier once the render loss stops falling.
    #[arg(long, default_value_t = 30)]
    pub refine_steps: usize,
    /// ε_α: new capture-fill Gaussians whose refined opacity is below this are pruned.
    #[arg(long, default_value_t = 0.01)]
    pub prune_alpha: f32,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Texture slices per axis (the paper uses 40).
    #[arg(long, default_value_t = 40)]
    pub slices: usize,
    /// Texture refinement iterations at most (stops earlier on convergence).
    #[arg(long, default_value_t = 5)]
    pub texture_iterations: usize,
    /// Longest side of a texture slice in pixels (what an external inpainter receives; the
    /// paper's diffusion inpainter works at 1024).
    #[arg(long, default_value_t = 96, value_parser = clap::value_parser!(u32).range(8..=4096))]
    pub texture_resolution: u32,
}

impl PrepareArgs {
    pub fn requested(&self) -> bool {
        self.fill || self.texture.is_some() || self.segment.is_some()
    }

    pub fn options(&self, verbose: bool) -> Result<splatbake::prepare::pipeline::PrepareOptions> {
        let segment = match &self.segment {
            Some(p) => Some(splatbake::prepare::segment::SegmentFile::load(p)?),
            None => None,
        };
        Ok(splatbake::prepare::pipeline::PrepareOptions {
            fill: self.fill,
            dx: self.dx,
            spacing: self.spacing,
            texture: self.texture.clone(),
            prompt: self.prompt.clone(),
            seed: self.seed,
            segment,
            tau_d: self.tau_d,
            refine_steps: Some(self.refine_steps),
            prune_alpha: Some(self.prune_alpha),
            slices: self.slices,
            texture_iterations: Some(self.texture_iterations),
            texture_resolution: Some(self.texture_resolution),
            verbose,
        })
    }
}

/// How to write each format.
#[derive(clap::Args, Debug, Clone)]
pub struct WriteArgs {
    /// PLY encoding.
    #[arg(long, value_enum, default_value_t = PlyEncodingArg::BinaryLittleEndian)]
    pub ply_encoding: PlyEncodingArg,
    /// Always write the `material_id` PLY property (it is written anyway when any id is non-zero).
    #[arg(long)]
    pub material_id: bool,
    /// SPZ version: 2 or 3 (gzip), 4 (zstd streams).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(2..=4))]
    pub spz_version: u32,
    /// Write .glb/.gltf splats SPZ-compressed (KHR_gaussian_splatting_compression_spz_2).
    #[arg(long)]
    pub gltf_spz: bool,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy)]
pub enum PlyEncodingArg {
    BinaryLittleEndian,
    BinaryBigEndian,
    Ascii,
}

impl WriteArgs {
    pub fn options(&self) -> WriteOptions {
        let encoding = match self.ply_encoding {
            PlyEncodingArg::BinaryLittleEndian => ply::PlyEncoding::BinaryLittleEndian,
            PlyEncodingArg::BinaryBigEndian => ply::PlyEncoding::BinaryBigEndian,
            PlyEncodingArg::Ascii => ply::PlyEncoding::Ascii,
        };
        WriteOptions {
            ply: ply::PlyWriteOptions { encoding, material_id: self.material_id, comments: Vec::new() },
            spz: spz::SpzWriteOptions { version: self.spz_version, ..Default::default() },
            gltf: formats::gltf_splat::GltfWriteOptions { spz: self.gltf_spz },
            ..Default::default()
        }
    }
}

pub fn run(args: Args, progress: ProgressMode) -> Result<()> {
    // Fail on an unknown output format before reading a large input.
    formats::Format::from_extension(&args.output)?;
    // Splat files are only read (unless asked to prepare); meshes and points always prepare.
    let prepares = args.prepare.requested() || formats::sniff(&args.input) != formats::InputKind::Splats;
    let cloud = if let Some(k) = args.frame {
        let mut head = [0u8; 8];
        let read = std::fs::File::open(&args.input).and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head));
        if read.is_ok() && !formats::splat4d::is_splat4d(&head) || args.prepare.requested() {
            let message = format!(
                "--frame {k}: {} is not a .splat4d bake (--frame extracts one frame of a .splat4d, without --fill/--texture/--segment)",
                args.input.display()
            );
            clap::Error::raw(clap::error::ErrorKind::ArgumentConflict, message + "\n").exit();
        }
        let read = Progress::new(progress, "read", 1);
        let cloud = formats::splat4d::Splat4d::open(&args.input)?.frame_number(k)?;
        read.finish(&format!("frame {k}: {} Gaussians", cloud.len()));
        cloud
    } else if prepares {
        let opts = args.prepare.options(!matches!(progress, ProgressMode::None))?;
        let stage = Progress::new(progress, "prepare", 1);
        let (cloud, report) = splatbake::prepare::pipeline::prepare_file(&args.input, &opts)?;
        let mut summary =
            format!("{} Gaussians ({} surface, {} interior)", report.gaussians, report.surface, report.interior);
        let best = report.refine_losses.iter().copied().reduce(f32::min);
        if report.refine_fill_hidden {
            summary += &format!("; opacity refinement: every new Gaussian hidden, loss 0, {} pruned", report.pruned);
        } else if let (Some(first), Some(last)) = (report.refine_losses.first(), best) {
            summary += &format!(
                "; opacity refinement {} steps, loss {first:.3e} → {last:.3e}, {} pruned",
                report.refine_losses.len() - 1,
                report.pruned
            );
        }
        stage.finish(&summary);
        for w in &report.warnings {
            eprintln!("warning: {}: {w}", args.input.display());
        }
        cloud
    } else {
        let read = Progress::new(progress, "read", 1);
        let opened = formats::open(&args.input)?;
        for w in &opened.warnings {
            log::warn!("{}: {w}", args.input.display());
        }
        let formats::Content::Splats(cloud) = opened.content else {
            anyhow::bail!("{}: changed while being read (no longer a splat file)", args.input.display());
        };
        read.finish(&format!("{} Gaussians", cloud.len()));
        cloud
    };
    if formats::Format::from_extension(&args.output)? == formats::Format::Splat && cloud.sh_degree > 0 {
        eprintln!(
            "warning: {}: .splat has no SH bands; dropping degree 1..{} for {} Gaussians",
            args.output.display(),
            cloud.sh_degree,
            cloud.len()
        );
    }
    let write = Progress::new(progress, "write", 1);
    let mut options = args.write.options();
    options.ply.material_id |= args.prepare.segment.is_some();
    formats::write_cloud_with(&args.output, &cloud, &options)?;
    write.finish(&args.output.display().to_string());
    Ok(())
}
