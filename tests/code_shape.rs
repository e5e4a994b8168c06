//! The code's shape, kept by a test: one-way layers between the stage folders, and no function
//! in `src/` longer than 150 lines.

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("read src") {
        let path = entry.expect("entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// Lines of code (not comments) under `folder` that name `crate::<forbidden>`.
fn imports(folder: &str, forbidden: &str) -> Vec<String> {
    let mut files = Vec::new();
    let root = src().join(folder);
    if root.is_dir() {
        rust_files(&root, &mut files);
    } else {
        files.push(src().join(format!("{folder}.rs")));
    }
    let needle = format!("crate::{forbidden}");
    let mut hits = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).expect("read");
        for (i, line) in text.lines().enumerate() {
            let code = line.trim_start();
            if code.starts_with("//") {
                continue;
            }
            let at = code.find(&needle);
            let next = at.and_then(|a| code[a + needle.len()..].chars().next());
            if at.is_some() && !next.is_some_and(|c| c.is_alphanumeric() || c == '_') {
                hits.push(format!("{}:{}: {}", f.display(), i + 1, code));
            }
        }
    }
    hits
}

#[test]
fn layers_point_one_way() {
    for (folder, forbidden) in [
        ("sim", "scene"),
        ("sim", "render"),
        ("sim", "cache"),
        ("sim", "prepare"),
        ("prepare", "cache"),
        ("report", "bake"),
        ("gaussians", "formats"),
        ("gaussians", "sim"),
        ("gaussians", "scene"),
        ("formats", "scene"),
        ("formats", "sim"),
        ("formats", "prepare"),
    ] {
        let hits = imports(folder, forbidden);
        assert!(hits.is_empty(), "src/{folder} must not use crate::{forbidden}:\n{}", hits.join("\n"));
    }
}

/// `(file, line, name, length)` of every `fn` whose body runs past `limit` lines (by braces,
/// skipping strings, chars and comments well enough for this code base).
fn long_functions(limit: usize) -> Vec<String> {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut long = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).expect("read");
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            let t = line.trim_start();
            let is_fn = ["fn ", "pub fn ", "pub(crate) fn ", "pub(super) fn ", "async fn ", "const fn "]
                .iter()
                .any(|p| t.starts_with(p));
            if !is_fn || t.ends_with(';') {
                continue;
            }
            let mut depth = 0i32;
            let mut opened = false;
            let mut end = i;
            'scan: for (j, l) in lines.iter().enumerate().skip(i) {
                let code = l.split("//").next().unwrap_or("");
                let mut in_str = false;
                let mut prev = ' ';
                for c in code.chars() {
                    if c == '"' && prev != '\\' {
                        in_str = !in_str;
                    }
                    if !in_str {
                        if c == '{' {
                            depth += 1;
                            opened = true;
                        } else if c == '}' {
                            depth -= 1;
                        } else if c == ';' && !opened && depth == 0 {
                            break 'scan;
                        }
                    }
                    prev = c;
                }
                if opened && depth <= 0 {
                    end = j;
                    break;
                }
            }
            let len = end + 1 - i;
            if len > limit {
                let name = t.split('(').next().unwrap_or(t);
                long.push(format!("{}:{}: {name} ({len} lines)", f.display(), i + 1));
            }
        }
    }
    long
}

#[test]
fn no_function_runs_past_150_lines() {
    let long = long_functions(150);
    assert!(long.is_empty(), "functions longer than 150 lines:\n{}", long.join("\n"));
}

#[test]
fn the_length_check_sees_long_functions() {
    // The checker itself must find something at a low limit, or it checks nothing.
    assert!(long_functions(60).len() > 3, "{:?}", long_functions(60));
}

// ---- No file readers under src/prepare (issue 26: `formats::open` is the one front door) ----

/// Calls that read a file, or decode one named by path. `std::fs::read_dir` (batch discovery
/// lists folders) is not one, and writing (`fs::write`, `OpenOptions` without `.read(true)`) is
/// allowed.
const FILE_READS: &[&str] = &[
    "fs::read(",
    "fs::read_to_string(",
    "read_to_string(",
    "read_to_end(",
    "File::open(",
    ".read(true)",
    "BufReader::new(File",
    "from_reader(",
    "Mmap::map(",
    "image::open(",
    "ImageReader::open(",
    "ImageReader::new(",
    "image::load(",
    "load_from_memory",
    "Gltf::open(",
    "gltf::import(",
    "tobj::load_obj(",
    "tobj::load_mtl(",
    "stl_io::read_stl(",
];

/// The code of a line: `None` for a comment line, else the text before a `//` that is not
/// inside a string.
fn code_of(line: &str) -> Option<&str> {
    let t = line.trim_start();
    if t.starts_with("//") {
        return None;
    }
    let (mut in_str, mut prev) = (false, ' ');
    for (i, c) in t.char_indices() {
        if c == '"' && prev != '\\' {
            in_str = !in_str;
        }
        if !in_str && c == '/' && prev == '/' {
            return Some(&t[..i - 1]);
        }
        prev = c;
    }
    Some(t)
}

/// `label:line: code` for every line of `text` that reads a file.
fn file_reads(label: &str, text: &str) -> Vec<String> {
    let mut hits = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let Some(code) = code_of(line) else { continue };
        if FILE_READS.iter().any(|r| code.contains(r)) {
            hits.push(format!("{label}:{}: {}", i + 1, line.trim()));
        }
    }
    hits
}

#[test]
fn no_file_readers_under_src_prepare() {
    let mut files = Vec::new();
    rust_files(&src().join("prepare"), &mut files);
    assert!(files.len() > 5, "src/prepare has {} files", files.len());
    let mut hits = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).expect("read");
        hits.extend(file_reads(&f.display().to_string(), &text));
    }
    assert!(
        hits.is_empty(),
        "src/prepare reads files itself; read them through a function in src/formats:\n{}",
        hits.join("\n")
    );
}

#[test]
fn the_file_reader_check_sees_a_reader() {
    let sample = "let bytes = std::fs::read(path).map_err(io)?;\n\
                  // std::fs::read(path) in a comment is not code\n\
                  for entry in std::fs::read_dir(dir)? {}\n\
                  let img = image::open(&p)?; // and a trailing comment\n\
                  std::fs::write(&out, text)?; // std::fs::read( after the code is a comment\n\
                  let f = std::fs::OpenOptions::new().read(true).open(&p)?;\n\
                  let s = \"http://example\"; let r = std::io::BufReader::new(File::open(p)?);";
    let hits = file_reads("sample", sample);
    let lines: Vec<&str> = hits.iter().map(|h| h.split(':').nth(1).unwrap_or("")).collect();
    assert_eq!(lines, ["1", "4", "6", "7"], "{hits:?}");
}
