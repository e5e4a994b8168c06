//! Many objects: list the inputs (a folder or a JSONL manifest), take this shard's share, skip
//! finished ones on `--resume`, prepare the rest in parallel, and log one JSON line per object
//! (counts, timings, or the error) — a bad object never stops the batch.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::pipeline::{prepare_file, PrepareOptions};
use super::AssetError;
use crate::formats::FormatError;

/// Input extensions a folder listing picks up.
pub const INPUT_EXTENSIONS: &[&str] =
    &["glb", "gltf", "obj", "stl", "usd", "usda", "usdc", "usdz", "fbx", "ply", "spz", "splat"];

/// Why an object failed, for the manifest's `cause` and the summary counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureCause {
    /// A required glTF extension or a file format splatbake does not read.
    UnsupportedExtension,
    /// The file does not parse or breaks its format's rules.
    BrokenFile,
    /// It ran past the per-object time limit.
    Timeout,
    /// Anything else (bad options, a failing inpainter, a write error).
    Other,
}

impl FailureCause {
    pub fn of(error: &AssetError) -> Self {
        match error {
            AssetError::Format(FormatError::UnsupportedExtension { .. } | FormatError::UnsupportedFormat { .. }) => {
                Self::UnsupportedExtension
            }
            AssetError::Io { .. } | AssetError::Format(_) => Self::BrokenFile,
            _ => Self::Other,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::UnsupportedExtension => "unsupported_extension",
            Self::BrokenFile => "broken_file",
            Self::Timeout => "timeout",
            Self::Other => "other",
        }
    }
}

/// This process's share of the inputs: item `i` belongs to shard `i % count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// `K/N` with `0 ≤ K < N` (Slurm: `--array=0-(N-1)`, `--shard $SLURM_ARRAY_TASK_ID/N`).
    pub fn parse(text: &str) -> Result<Shard, String> {
        let (k, n) = text.split_once('/').ok_or_else(|| format!("`{text}`: expected K/N, e.g. 0/4"))?;
        let index: usize = k.trim().parse().map_err(|_| format!("`{text}`: K is not a number"))?;
        let count: usize = n.trim().parse().map_err(|_| format!("`{text}`: N is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("`{text}`: need 0 ≤ K < N"));
        }
        Ok(Shard { index, count })
    }
}

/// One manifest line in (`{"input": "a.glb", "output": "a.ply"}`; `output` optional, relative
/// paths relative to the manifest).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestItem {
    input: PathBuf,
    output: Option<PathBuf>,
}

/// One object to prepare.
#[derive(Debug, Clone, PartialEq)]
pub struct Item {
    pub input: PathBuf,
    /// File name of the output inside the output folder.
    pub output: PathBuf,
}

/// One result line of `manifest.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ResultLine {
    pub input: String,
    pub output: String,
    /// `ok`, `error` or `skipped` (already done, `--resume`).
    pub status: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Why it failed (`status` = `error`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cause: Option<FailureCause>,
    /// Lossy steps of the import (downsampled textures, unapplied optional extensions).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    #[serde(default)]
    pub gaussians: usize,
    #[serde(default)]
    pub surface: usize,
    #[serde(default)]
    pub interior: usize,
    #[serde(default)]
    pub seconds: f64,
    #[serde(default)]
    pub fill_s: f64,
    #[serde(default)]
    pub texture_s: f64,
    /// The interior texture's final slice loss (masked MSE against the inpainted targets).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub texture_loss: Option<f32>,
}

/// The inputs of a folder (sorted, recursive) or a JSONL manifest.
pub fn list_inputs(source: &Path) -> Result<Vec<Item>, AssetError> {
    let io = |e| AssetError::Io { path: source.to_path_buf(), source: e };
    let mut items = Vec::new();
    if source.is_dir() {
        let mut stack = vec![source.to_path_buf()];
        let mut files = Vec::new();
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(&dir).map_err(io)? {
                let path = entry.map_err(io)?.path();
                if path.is_dir() {
                    stack.push(path);
                } else if path
                    .extension()
                    .is_some_and(|e| INPUT_EXTENSIONS.contains(&e.to_string_lossy().to_ascii_lowercase().as_str()))
                {
                    files.push(path);
                }
            }
        }
        files.sort();
        for input in files {
            let rel = input.strip_prefix(source).unwrap_or(&input).with_extension("ply");
            // Flatten sub-folders into the name so outputs cannot collide.
            let name = rel.to_string_lossy().replace(['/', '\\'], "__");
            items.push(Item { input, output: PathBuf::from(name) });
        }
    } else {
        let text = crate::formats::side_files::read_text(source)?;
        let base = source.parent().unwrap_or(Path::new("."));
        for (n, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let item: ManifestItem = serde_json::from_str(line)
                .map_err(|e| AssetError::invalid(format!("{} line {}", source.display(), n + 1), e.to_string()))?;
            let input = if item.input.is_absolute() { item.input } else { base.join(item.input) };
            let output = item.output.unwrap_or_else(|| {
                PathBuf::from(input.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default())
                    .with_extension("ply")
            });
            items.push(Item { input, output });
        }
    }
    Ok(items)
}

/// Batch settings.
pub struct BatchOptions {
    pub out_dir: PathBuf,
    pub jobs: usize,
    pub shard: Option<Shard>,
    pub resume: bool,
    pub prepare: PrepareOptions,
    /// Longest one object may take; past it the object is logged as a timeout and the batch
    /// goes on (its worker thread is abandoned and ends with the process).
    pub timeout: Option<std::time::Duration>,
}

/// Totals of a batch run.
#[derive(Debug, Clone, Default)]
pub struct BatchSummary {
    pub ok: usize,
    pub failed: usize,
    pub skipped: usize,
    /// Failures by cause.
    pub causes: std::collections::BTreeMap<FailureCause, usize>,
    pub manifest: PathBuf,
    pub seconds: f64,
}

/// The manifest file of a shard: `manifest.jsonl`, or `manifest.K-of-N.jsonl` for a shard, so
/// shards never write the same file (`cat manifest*.jsonl` merges them).
pub fn manifest_path(out_dir: &Path, shard: Option<Shard>) -> PathBuf {
    match shard {
        Some(s) if s.count > 1 => out_dir.join(format!("manifest.{}-of-{}.jsonl", s.index, s.count)),
        _ => out_dir.join("manifest.jsonl"),
    }
}

/// Runs the batch; `on_progress(done, total, last_output)` after each object.
pub fn run_batch(
    items: &[Item],
    opts: &BatchOptions,
    on_progress: &(dyn Fn(u64, u64, &str) + Sync),
) -> Result<BatchSummary, AssetError> {
    let start = Instant::now();
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |e| AssetError::Io { path, source: e }
    };
    std::fs::create_dir_all(&opts.out_dir).map_err(io(&opts.out_dir))?;
    let mine: Vec<&Item> = items
        .iter()
        .enumerate()
        .filter(|(i, _)| opts.shard.is_none_or(|s| i % s.count == s.index))
        .map(|(_, it)| it)
        .collect();
    let manifest = manifest_path(&opts.out_dir, opts.shard);
    // One process per shard and folder: a second one would convert the same objects and
    // interleave the same manifest. Shards have locks of their own, so an array shares a folder.
    let _lock = crate::util::lock::lock_folder(&opts.out_dir, &lock_name(opts.shard))
        .map_err(|e| AssetError::invalid("batch", e.to_string()))?;
    let recorded = if opts.resume { recorded_ok(&manifest).map_err(io(&manifest))? } else { Default::default() };
    let summary_path = manifest.with_extension("summary.json");
    remove_stale_outputs(&opts.out_dir, &mine, &summary_path).map_err(io(&opts.out_dir))?;
    // Without --resume a new run starts a new manifest; with it, results are appended.
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(opts.resume)
        .write(true)
        .truncate(!opts.resume)
        .open(&manifest)
        .map_err(io(&manifest))?;
    let log = Mutex::new(std::io::LineWriter::new(file));
    let write_line = |line: &ResultLine| -> Result<(), AssetError> {
        let text = serde_json::to_string(line).map_err(|e| AssetError::invalid("manifest", e.to_string()))?;
        let mut w = log.lock().map_err(|_| AssetError::invalid("manifest", "log lock poisoned"))?;
        writeln!(w, "{text}").map_err(io(&manifest))
    };
    let done = AtomicU64::new(0);
    let total = mine.len() as u64;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.jobs.max(1))
        .build()
        .map_err(|e| AssetError::invalid("--jobs", e.to_string()))?;
    let results: Vec<Result<&'static str, AssetError>> = pool.install(|| {
        mine.par_iter()
            .map(|item| {
                let output = opts.out_dir.join(&item.output);
                let mut line = ResultLine {
                    input: item.input.display().to_string(),
                    output: output.display().to_string(),
                    status: String::new(),
                    error: None,
                    cause: None,
                    warnings: Vec::new(),
                    gaussians: 0,
                    surface: 0,
                    interior: 0,
                    seconds: 0.0,
                    fill_s: 0.0,
                    texture_s: 0.0,
                    texture_loss: None,
                };
                // Outputs are written atomically, so an existing file is a finished one; it is
                // skipped when the manifest recorded it too (a run killed between the two
                // converts it again, so every object is recorded `ok` exactly once).
                let done_before = recorded.contains(&line.output) && output.is_file();
                let status = if opts.resume && done_before {
                    line.status = "skipped".into();
                    "skipped"
                } else {
                    let t = Instant::now();
                    let result =
                        prepare_within(&item.input, &opts.prepare, opts.timeout).and_then(|(cloud, report)| {
                            let mut w = crate::formats::WriteOptions::default();
                            w.ply.material_id = opts.prepare.segment.is_some();
                            crate::formats::write_cloud_with(&output, &cloud, &w).map_err(|e| {
                                Failure::Error(AssetError::invalid(output.display().to_string(), e.to_string()))
                            })?;
                            Ok(report)
                        });
                    line.seconds = t.elapsed().as_secs_f64();
                    match result {
                        Ok(r) => {
                            line.status = "ok".into();
                            line.warnings = r.warnings.clone();
                            (line.gaussians, line.surface, line.interior) = (r.gaussians, r.surface, r.interior);
                            (line.fill_s, line.texture_s) = (r.fill_s, r.texture_s);
                            line.texture_loss = r.texture_losses.last().copied();
                            "ok"
                        }
                        Err(failure) => {
                            let (cause, message) = match failure {
                                Failure::Error(e) => (FailureCause::of(&e), e.to_string()),
                                Failure::Timeout(limit) => {
                                    (FailureCause::Timeout, format!("took longer than {:.0} s", limit.as_secs_f64()))
                                }
                            };
                            line.status = "error".into();
                            line.error = Some(message.clone());
                            line.cause = Some(cause);
                            log::warn!("batch: {}: {message}", item.input.display());
                            cause.name()
                        }
                    }
                };
                write_line(&line)?;
                let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                on_progress(n, total, &item.output.display().to_string());
                Ok(status)
            })
            .collect()
    });
    let mut summary = BatchSummary { manifest, ..BatchSummary::default() };
    for r in results {
        match r? {
            "ok" => summary.ok += 1,
            "skipped" => summary.skipped += 1,
            cause => {
                summary.failed += 1;
                let cause = [FailureCause::UnsupportedExtension, FailureCause::BrokenFile, FailureCause::Timeout]
                    .into_iter()
                    .find(|c| c.name() == cause)
                    .unwrap_or(FailureCause::Other);
                *summary.causes.entry(cause).or_insert(0) += 1;
            }
        }
    }
    summary.seconds = start.elapsed().as_secs_f64();
    write_summary(&summary, opts.shard)?;
    Ok(summary)
}

/// The lock of a batch (`batch.lock`) or of one shard (`batch.K-of-N.lock`) under
/// `OUT/.splatbake/`.
pub fn lock_name(shard: Option<Shard>) -> String {
    match shard {
        Some(s) if s.count > 1 => format!("batch.{}-of-{}.lock", s.index, s.count),
        _ => "batch.lock".into(),
    }
}

/// The outputs a manifest records as `ok`. A run killed or stopped by a full disk may have left
/// a partial last line; it is cut off here, so the lines appended next start on a line of
/// their own.
fn recorded_ok(manifest: &Path) -> std::io::Result<std::collections::HashSet<String>> {
    let text = match std::fs::read(manifest) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Default::default()),
        Err(e) => return Err(e),
    };
    let whole = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    if whole < text.len() {
        std::fs::OpenOptions::new().write(true).open(manifest)?.set_len(whole as u64)?;
    }
    let lines = String::from_utf8_lossy(&text[..whole]).into_owned();
    Ok(lines
        .lines()
        .filter_map(|l| serde_json::from_str::<ResultLine>(l).ok())
        .filter(|l| l.status == "ok")
        .map(|l| l.output)
        .collect())
}

/// Removes the temporaries a killed run of this shard left beside its outputs and its summary
/// (`.{name}.{random}.tmp`); other shards' are theirs to clean.
fn remove_stale_outputs(out_dir: &Path, mine: &[&Item], summary: &Path) -> std::io::Result<()> {
    let mut by_dir: std::collections::BTreeMap<PathBuf, std::collections::HashSet<String>> = Default::default();
    let outputs = mine.iter().map(|item| out_dir.join(&item.output));
    for output in outputs.chain([summary.to_path_buf()]) {
        if let (Some(dir), Some(name)) = (output.parent(), output.file_name()) {
            by_dir.entry(dir.to_path_buf()).or_default().insert(format!(".{}.", name.to_string_lossy()));
        }
    }
    for (dir, prefixes) in by_dir {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for entry in entries {
            let entry = entry?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let Some(dot) = name.strip_suffix(".tmp").and_then(|n| n.rfind('.')) else { continue };
            if prefixes.contains(&name[..=dot]) {
                std::fs::remove_file(entry.path())?;
            }
        }
    }
    Ok(())
}

/// `manifest[.K-of-N].summary.json`: the counts of this run, failures by cause.
fn write_summary(summary: &BatchSummary, shard: Option<Shard>) -> Result<(), AssetError> {
    let path = summary.manifest.with_extension("summary.json");
    let causes: serde_json::Map<String, serde_json::Value> =
        summary.causes.iter().map(|(c, n)| (c.name().to_string(), (*n).into())).collect();
    let value = serde_json::json!({
        "ok": summary.ok,
        "failed": summary.failed,
        "skipped": summary.skipped,
        "failed_by_cause": causes,
        "seconds": summary.seconds,
        "shard": shard.map(|s| format!("{}/{}", s.index, s.count)),
    });
    let text = serde_json::to_string_pretty(&value).map_err(|e| AssetError::invalid("summary", e.to_string()))?;
    crate::util::atomic::write_bytes_atomically(&path, (text + "\n").as_bytes())
        .map_err(|source| AssetError::Io { path, source })
}

enum Failure {
    Error(AssetError),
    Timeout(std::time::Duration),
}

/// [`prepare_file`] on a worker thread that is given up on after `timeout`.
fn prepare_within(
    input: &Path,
    opts: &PrepareOptions,
    timeout: Option<std::time::Duration>,
) -> Result<(crate::gaussians::Cloud, super::pipeline::PrepareReport), Failure> {
    let Some(limit) = timeout else { return prepare_file(input, opts).map_err(Failure::Error) };
    let (tx, rx) = std::sync::mpsc::channel();
    let (input, opts) = (input.to_path_buf(), opts.clone());
    std::thread::Builder::new()
        .name("batch-object".into())
        .spawn(move || {
            // The receiver may be gone after a timeout; then the result is dropped.
            let _ = tx.send(prepare_file(&input, &opts));
        })
        .map_err(|e| Failure::Error(AssetError::invalid("batch worker", e.to_string())))?;
    match rx.recv_timeout(limit) {
        Ok(result) => result.map_err(Failure::Error),
        Err(_) => Err(Failure::Timeout(limit)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_specs_parse_and_name_their_manifests() {
        assert_eq!(Shard::parse("1/4").unwrap(), Shard { index: 1, count: 4 });
        assert!(Shard::parse("4/4").is_err() && Shard::parse("x").is_err() && Shard::parse("0/0").is_err());
        let dir = Path::new("out");
        assert_eq!(manifest_path(dir, None), dir.join("manifest.jsonl"));
        assert_eq!(manifest_path(dir, Some(Shard { index: 2, count: 8 })), dir.join("manifest.2-of-8.jsonl"));
        assert_eq!(lock_name(None), "batch.lock");
        assert_eq!(lock_name(Some(Shard { index: 2, count: 8 })), "batch.2-of-8.lock");
    }

    /// A manifest cut off mid-line (a kill, a full disk) keeps its whole lines, loses the partial
    /// one, and only `ok` lines count as done.
    #[test]
    fn a_partial_manifest_line_is_cut_off_and_only_ok_lines_count() {
        let dir = tempfile::tempdir().unwrap();
        let manifest = dir.path().join("manifest.jsonl");
        let ok = r#"{"input":"a.obj","output":"out/a.ply","status":"ok"}"#;
        let error = r#"{"input":"b.obj","output":"out/b.ply","status":"error","error":"bad"}"#;
        std::fs::write(&manifest, format!("{ok}\n{error}\n{{\"input\":\"c.obj\",\"out")).unwrap();
        let done = recorded_ok(&manifest).unwrap();
        assert_eq!(done.into_iter().collect::<Vec<_>>(), vec!["out/a.ply".to_string()]);
        assert_eq!(std::fs::read_to_string(&manifest).unwrap(), format!("{ok}\n{error}\n"));
        assert!(recorded_ok(&dir.path().join("none.jsonl")).unwrap().is_empty());
    }
}
