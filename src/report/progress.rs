//! Progress for long work: indicatif bars for people, or one JSON object per line
//! (`stage`, `done`, `total`, `eta_s`, `message`) for the Blender add-on.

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
                let bar = ProgressBar::new(total);
                if let Ok(style) = ProgressStyle::with_template("{prefix:>12} [{bar:32}] {pos}/{len} {msg} (eta {eta})")
                {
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
                bar.set_position(done);
                if !message.is_empty() {
                    bar.set_message(message.to_string());
                }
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

    pub fn finish(&self, message: &str) {
        match &self.sink {
            Sink::Bar(bar) => bar.finish_with_message(message.to_string()),
            Sink::Json(_) => self.emit(self.total, message),
            Sink::Silent => {}
        }
    }

    fn emit(&self, done: u64, message: &str) {
        if let Sink::Json(_) = self.sink {
            let elapsed = self.started.elapsed().as_secs_f64();
            let eta = if done > 0 && self.total >= done {
                elapsed / done as f64 * (self.total - done) as f64
            } else {
                f64::NAN
            };
            let line = serde_json::json!({
                "stage": self.stage,
                "done": done,
                "total": self.total,
                "eta_s": if eta.is_finite() { serde_json::Value::from(eta) } else { serde_json::Value::Null },
                "message": message,
            });
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "{line}");
            let _ = out.flush();
        }
    }
}
