//! Where the library's `log` records go: warnings to stderr always, progress notes (info)
//! only when progress is shown. JSON progress gets one JSON object per record.

use splatbake::report::progress::ProgressMode;

struct StderrLogger {
    json: bool,
}

impl log::Log for StderrLogger {
    /// Only splatbake's own records: the GPU stack logs plenty that users need not see.
    fn enabled(&self, metadata: &log::Metadata) -> bool {
        metadata.level() <= log::max_level() && metadata.target().starts_with("splatbake")
    }

    fn log(&self, record: &log::Record) {
        if !self.enabled(record.metadata()) {
            return;
        }
        let message = record.args().to_string();
        if self.json {
            let level = if record.level() <= log::Level::Warn { "warning" } else { "info" };
            eprintln!("{}", serde_json::json!({ "stage": level, "message": message }));
        } else if record.level() <= log::Level::Warn {
            eprintln!("warning: {message}");
        } else {
            eprintln!("{message}");
        }
    }

    fn flush(&self) {}
}

/// Installs the logger once for this process.
pub fn install(progress: ProgressMode) {
    let json = matches!(progress, ProgressMode::Json);
    let level = if matches!(progress, ProgressMode::None) { log::LevelFilter::Warn } else { log::LevelFilter::Info };
    if log::set_boxed_logger(Box::new(StderrLogger { json })).is_ok() {
        log::set_max_level(level);
    }
}
