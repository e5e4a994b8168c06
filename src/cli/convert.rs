use std::path::PathBuf;

use anyhow::Result;

use splatbake::formats::{self, ply, spz, WriteOptions};
use splatbake::report::progress::{Progress, ProgressMode};

/// Convert a splat file to another format, chosen by the output's extension.
#[derive(clap::Args)]
#[command(after_help = "Formats: .ply (INRIA 3DGS), .spz (Niantic, v2/v3 gzip or v4 zstd), .splat (antimatter15, \
                  SH degree 0 only). Reading also accepts PlayCanvas compressed .ply.\n\
                  NaN/Inf Gaussians are dropped and zero quaternions set to the identity, with a warning.\n\n\
                  Examples:\n  splatbake convert capture.ply -o capture.spz\n  \
                  splatbake convert scene.spz -o scene.ply --ply-encoding ascii\n  \
                  splatbake convert guitar.compressed.ply -o guitar.splat")]
pub struct Args {
    /// The splat file to read.
    pub input: PathBuf,
    /// The file to write (format by extension); written atomically.
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub write: WriteArgs,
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
        }
    }
}

pub fn run(args: Args, progress: ProgressMode) -> Result<()> {
    // Fail on an unknown output format before reading a large input.
    formats::Format::from_extension(&args.output)?;
    let read = Progress::new(progress, "read", 1);
    let cloud = formats::read_cloud(&args.input)?;
    read.finish(&format!("{} Gaussians", cloud.len()));
    if formats::Format::from_extension(&args.output)? == formats::Format::Splat && cloud.sh_degree > 0 {
        eprintln!(
            "warning: {}: .splat has no SH bands; dropping degree 1..{} for {} Gaussians",
            args.output.display(),
            cloud.sh_degree,
            cloud.len()
        );
    }
    let write = Progress::new(progress, "write", 1);
    formats::write_cloud_with(&args.output, &cloud, &args.write.options())?;
    write.finish(&args.output.display().to_string());
    Ok(())
}
