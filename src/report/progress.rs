//! Progress for long work: indicatif bars for people at a terminal, plain `progress: ` lines on
//! stderr for logs and scripts (`progress: frame 3/24 12.5% eta 41 s (…)`), or one JSON object per
//! line (`stage`, `done`, `total`, `percent`, `eta_s`, `message`; within a unit also `progress`, the
//! units done including the current one's fraction, and `substep`) for the Blender add-on.

use std::io::Write;
use std::sync::Mutex;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum ProgressMode {
    /// Progress bars on stderr when it is a terminal, nothing otherwise.
    #[default]
    Auto,
    /// Plain `progress: UNIT N/M P% eta …` lines on stderr (what `auto` gives a bake whose
    /// stderr is not a terminal).
    Lines,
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
    /// What one unit is called in plain lines (`frame`), else the stage's name.
    unit: String,
    total: u64,
    started: Instant,
    /// Units already done when this run started (a resumed bake's frames): the rate, and so the
    /// ETA, counts only the units this run did.
    base: f64,
    sink: Sink,
}

enum Sink {
    Bar(ProgressBar),
    Json(Mutex<u64>),
    /// When the last within-unit line was printed.
    Lines(Mutex<Option<Instant>>),
    Silent,
}

/// Within a unit, plain lines come at most this often (a line per finished unit always).
const LINE_INTERVAL_S: f64 = 5.0;

/// Seconds as `41 s`, `3 min 20 s` or `1 h 05 min`.
pub fn human_duration(s: f64) -> String {
    if !s.is_finite() || s < 0.0 {
        return "?".into();
    }
    let s = s.round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, (s % 3600) / 60),
    }
}

impl Progress {
    pub fn new(mode: ProgressMode, stage: &str, total: u64) -> Self {
        Self::with_unit(mode, stage, stage, total)
    }

    /// As [`Progress::new`], calling one unit `unit` in plain lines (`frame 3/24`).
    pub fn with_unit(mode: ProgressMode, stage: &str, unit: &str, total: u64) -> Self {
        let sink = match mode {
            ProgressMode::Json => Sink::Json(Mutex::new(0)),
            ProgressMode::Lines => Sink::Lines(Mutex::new(None)),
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
        let p =
            Self { stage: stage.to_string(), unit: unit.to_string(), total, started: Instant::now(), base: 0.0, sink };
        if !matches!(p.sink, Sink::Lines(_)) {
            p.emit(0, "");
        }
        p
    }

    /// Marks the first `done` units as finished before this run (a `--resume`d or
    /// `--from-frame` bake), so the ETA is not the time of the units this run did spread over all.
    pub fn resumed_at(mut self, done: u64) -> Self {
        self.base = done.min(self.total) as f64;
        if let Sink::Bar(bar) = &self.sink {
            bar.set_position(done * SUB);
            bar.reset_eta();
        }
        self
    }

    /// Estimated seconds left when `progress` of `total` units are done.
    fn eta(&self, progress: f64) -> f64 {
        eta_from(self.started.elapsed().as_secs_f64(), self.base, progress, self.total as f64)
    }

    /// One plain line on stderr: `progress: frame 3/24 12.5% eta 41 s (message)`.
    fn line(&self, done: u64, progress: f64, message: &str) {
        let percent = if self.total > 0 { 100.0 * progress / self.total as f64 } else { 100.0 };
        let tail = if message.is_empty() { String::new() } else { format!(" ({message})") };
        let eta = human_duration(self.eta(progress));
        let mut err = std::io::stderr().lock();
        let _ = writeln!(err, "progress: {} {done}/{} {percent:.1}% eta {eta}{tail}", self.unit, self.total);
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
            Sink::Lines(_) => self.line(done, done as f64, message),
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
            Sink::Lines(last) => {
                let Ok(mut last) = last.lock() else { return };
                if last.is_some_and(|t| t.elapsed().as_secs_f64() < LINE_INTERVAL_S) {
                    return;
                }
                *last = Some(Instant::now());
                self.line(done, done as f64 + fraction, message);
            }
            Sink::Silent => {}
        }
    }

    pub fn finish(&self, message: &str) {
        match &self.sink {
            Sink::Bar(bar) => bar.finish_with_message(message.to_string()),
            Sink::Json(_) => self.emit(self.total, message),
            Sink::Lines(_) => {
                let took = human_duration(self.started.elapsed().as_secs_f64());
                let _ = writeln!(std::io::stderr().lock(), "progress: {} {message} in {took}", self.stage);
            }
            Sink::Silent => {}
        }
    }

    fn emit(&self, done: u64, message: &str) {
        self.emit_line(done, done as f64, None, message);
    }

    /// One JSON line; `progress` is the units done including a fraction of the current one.
    fn emit_line(&self, done: u64, progress: f64, substep: Option<u32>, message: &str) {
        if let Sink::Json(_) = self.sink {
            let eta = self.eta(progress);
            let percent = if self.total > 0 { 100.0 * progress / self.total as f64 } else { 100.0 };
            let mut line = serde_json::json!({
                "stage": self.stage,
                "done": done,
                "total": self.total,
                "percent": percent,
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

/// Seconds left at `progress` of `total` units when `elapsed` seconds did the units past `base`;
/// unknown (NaN) until this run has done some.
fn eta_from(elapsed: f64, base: f64, progress: f64, total: f64) -> f64 {
    let done_here = progress - base;
    if done_here > 0.0 && total >= progress {
        elapsed / done_here * (total - progress)
    } else {
        f64::NAN
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bake resumed at frame 10 of 24 that took 20 s for 2 frames has 12 × 10 s left, not
    /// 20 s / 12 × 12; before it did a frame the ETA is unknown.
    #[test]
    fn a_resumed_run_counts_only_its_own_rate() {
        assert_eq!(eta_from(20.0, 10.0, 12.0, 24.0), 120.0);
        assert!(eta_from(0.5, 10.0, 10.0, 24.0).is_nan());
        assert_eq!(eta_from(20.0, 0.0, 2.0, 24.0), 220.0);
    }

    #[test]
    fn durations_read_as_people_say_them() {
        assert_eq!(human_duration(41.2), "41 s");
        assert_eq!(human_duration(200.0), "3 min 20 s");
        assert_eq!(human_duration(3900.0), "1 h 05 min");
        assert_eq!(human_duration(f64::NAN), "?");
    }
}
