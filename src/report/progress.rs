//! Progress for long work: indicatif bars for people, or one JSON object per line
//! (`stage`, `done`, `total`, `eta_s`, `message`; within a unit also `progress`, the units done
//! including the current one's fraction, and `substep`) for the Blender add-on.

use std::io::Write;
use std::sync::Mutex;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum ProgressMode {
    /// Progress bars on stderr when it is a terminal, nothing otherwise.
    #[default]
    Auto,
    /// One JSON object per line on stdout.
    Json,
    /// Nothing.
    None,
}

/// Bar positions per unit, so a fraction of a unit shows.
const SUB: u64 = 1000;

/// One stage's progress. Cheap to update from many threads.
pub struct Progress {
    stage: String,
    total: u64,
    started: Instant,
    sink: Sink,
}

enum Sink {
    Bar(ProgressBar),
    Json(Mutex<u64>),
    Silent,
}

impl Progress {
    pub fn new(mode: ProgressMode, stage: &str, total: u64) -> Self {
        let sink = match mode {
            ProgressMode::Json => Sink::Json(Mutex::new(0)),
            ProgressMode::None => Sink::Silent,
            ProgressMode::Auto => {
                let bar = ProgressBar::new(total * SUB);
                if let Ok(style) = ProgressStyle::with_template("{prefix:>12} [{bar:32}] {msg} (eta {eta})") {
                    bar.set_style(style.progress_chars("=> "));
                }
                bar.set_prefix(stage.to_string());
                Sink::Bar(bar)
            }
        };
        let p = Self { stage: stage.to_string(), total, started: Instant::now(), sink };
        p.emit(0, "");
        p
    }

    /// Reports that `done` of `total` units are finished.
    pub fn set(&self, done: u64, message: &str) {
        match &self.sink {
            Sink::Bar(bar) => {
                bar.set_position(done * SUB);
                bar.set_message(format!("{done}/{} {message}", self.total));
            }
            Sink::Json(last) => {
                if let Ok(mut last) = last.lock() {
                    *last = done;
                }
                self.emit(done, message);
            }
            Sink::Silent => {}
        }
    }

    /// Reports that `done` units are finished and `fraction` (0..1) of the next, at its
    /// `substep`: a long unit moves, and the ETA counts the part done.
    pub fn set_within(&self, done: u64, fraction: f64, substep: u32, message: &str) {
        let fraction = fraction.clamp(0.0, 1.0);
        match &self.sink {
            Sink::Bar(bar) => {
                bar.set_position(done * SUB + (fraction * SUB as f64) as u64);
                bar.set_message(format!("{done}/{} {message}", self.total));
            }
            Sink::Json(_) => self.emit_line(done, done as f64 + fraction, Some(substep), message),
            Sink::Silent => {}
        }
    }

    pub fn finish(&self, message: &str) {
        match &self.sink {
            Sink::Bar(bar) => bar.finish_with_message(message.to_string()),
            Sink::Json(_) => self.emit(self.total, message),
            Sink::Silent => {}
        }
    }

    fn emit(&self, done: u64, message: &str) {
        self.emit_line(done, done as f64, None, message);
    }

    /// One JSON line; `progress` is the units done including a fraction of the current one.
    fn emit_line(&self, done: u64, progress: f64, substep: Option<u32>, message: &str) {
        if let Sink::Json(_) = self.sink {
            let elapsed = self.started.elapsed().as_secs_f64();
            let total = self.total as f64;
            let eta =
                if progress > 0.0 && total >= progress { elapsed / progress * (total - progress) } else { f64::NAN };
            let mut line = serde_json::json!({
                "stage": self.stage,
                "done": done,
                "total": self.total,
                "eta_s": if eta.is_finite() { serde_json::Value::from(eta) } else { serde_json::Value::Null },
                "message": message,
            });
            if let Some(substep) = substep {
                line["progress"] = serde_json::json!(progress);
                line["substep"] = serde_json::json!(substep);
            }
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "{line}");
            let _ = out.flush();
        }
    }
}
