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

// ---------------------------------------------------------------------------------------------
// Renderers return images, one definition per material model, no circles (issue 26). Each check
// works on `(path, text)` pairs, so its self-test can hand it a made-up file that must trip it.
// ---------------------------------------------------------------------------------------------

/// Every `.rs` file under `src/<folder>` (all of `src/` for ""), as `(path from src/, text)`.
fn sources(folder: &str) -> Vec<(String, String)> {
    let mut files = Vec::new();
    rust_files(&src().join(folder), &mut files);
    files.sort();
    files
        .into_iter()
        .map(|f| {
            let rel = f.strip_prefix(src()).expect("under src").to_string_lossy().replace('\\', "/");
            (rel, std::fs::read_to_string(&f).expect("read"))
        })
        .collect()
}

/// The code of a line: without its `//` comment (doc comments included).
fn code_without_comment(line: &str) -> &str {
    line.find("//").map_or(line, |at| &line[..at])
}

/// `path:line: code` of every code line that writes (or opens for writing) a file.
fn file_writes(files: &[(String, String)]) -> Vec<String> {
    const WRITES: &[&str] = &[
        "std::fs::",
        "fs::write",
        "fs::create_dir",
        "File::create",
        "File::options",
        "OpenOptions",
        "BufWriter::new(File",
        "image::save",
        ".save(",
        ".save_with_format(",
        "to_file(",
        "write_atomically",
        "write_bytes_atomically",
        "util::atomic",
    ];
    let mut hits = Vec::new();
    for (path, text) in files {
        for (i, line) in text.lines().enumerate() {
            let code = code_without_comment(line);
            if WRITES.iter().any(|w| code.contains(w)) {
                hits.push(format!("{path}:{}: {}", i + 1, line.trim()));
            }
        }
    }
    hits
}

#[test]
fn render_writes_no_files() {
    let hits = file_writes(&sources("render"));
    assert!(hits.is_empty(), "src/render computes images; crate::cache writes them:\n{}", hits.join("\n"));
}

#[test]
fn the_write_check_sees_a_write() {
    let file = |text: &str| vec![("render/x.rs".to_string(), text.to_string())];
    assert_eq!(file_writes(&file("let f = std::fs::File::create(p)?;")).len(), 1);
    assert_eq!(file_writes(&file("crate::util::atomic::write_bytes_atomically(p, &b)?;")).len(), 1);
    assert_eq!(file_writes(&file("img.save(&path)?;")).len(), 1);
    assert!(file_writes(&file("/// Like `std::fs::write`, but ...\nlet x = 1; // fs::write")).is_empty());
}

/// `path:line` of every definition `item` (e.g. `enum ModelKind`), public or not.
fn definitions(files: &[(String, String)], item: &str) -> Vec<String> {
    let mut found = Vec::new();
    for (path, text) in files {
        for (i, line) in text.lines().enumerate() {
            let code = code_without_comment(line).trim_start();
            let code = code.strip_prefix("pub").map_or(code, |rest| {
                let rest = rest.trim_start();
                rest.strip_prefix('(').and_then(|r| r.split_once(')')).map_or(rest, |(_, r)| r).trim_start()
            });
            let rest = code.strip_prefix(item);
            if rest.is_some_and(|r| !r.starts_with(|c: char| c.is_alphanumeric() || c == '_')) {
                found.push(format!("{path}:{}", i + 1));
            }
        }
    }
    found
}

#[test]
fn every_material_model_enum_is_defined_once() {
    for item in ["enum ModelKind", "enum ReturnMap"] {
        let found = definitions(&sources(""), item);
        assert_eq!(found.len(), 1, "`{item}` must be defined once in src/, found: {found:?}");
    }
}

#[test]
fn the_definition_check_counts_definitions() {
    let files = vec![
        ("a.rs".to_string(), "pub enum ModelKind {\n}\n// enum ModelKind\n".to_string()),
        ("b.rs".to_string(), "pub(crate) enum ModelKind { A }\nenum ModelKindOld {}\nuse x::ModelKind;".into()),
    ];
    assert_eq!(definitions(&files, "enum ModelKind"), ["a.rs:1", "b.rs:1"]);
}

/// One source file as a module: its path under `src/`, its module path (`sim::gpu::buffers` →
/// `["sim", "gpu", "buffers"]`), whether it is a folder's module (`mod.rs`, `lib.rs`), and the
/// modules it declares with `mod name;`.
struct ModuleFile {
    path: String,
    module: Vec<String>,
    folder: bool,
    text: String,
    children: Vec<String>,
}

impl ModuleFile {
    fn new(path: &str, text: &str) -> ModuleFile {
        let mut module: Vec<String> = path.trim_end_matches(".rs").split('/').map(String::from).collect();
        let folder = matches!(module.last().map(String::as_str), Some("mod" | "lib" | "main"));
        if folder {
            module.pop();
        }
        let children = text
            .lines()
            .filter_map(|l| {
                let t = code_without_comment(l).trim();
                let t = t.strip_prefix("pub ").or_else(|| t.strip_prefix("pub(crate) ")).unwrap_or(t);
                t.strip_prefix("mod ")?.strip_suffix(';').map(|n| n.trim().to_string())
            })
            .collect();
        ModuleFile { path: path.into(), module, folder, text: text.into(), children }
    }
}

/// A path a file names: its text (`super::kernels::{Slot, Kernel}`), how many inline modules
/// deep it stands, and whether it is a `pub use` (a re-export).
struct Named {
    path: String,
    inline: usize,
    reexport: bool,
}

/// The line opens an inline module (`mod tests {`, `mod $name {` in a macro).
fn opens_inline_module(code: &str) -> bool {
    let t = code.trim();
    let t = t.strip_prefix("pub ").or_else(|| t.strip_prefix("pub(crate) ")).or_else(|| t.strip_prefix("pub(super) "));
    let t = t.unwrap_or(code.trim());
    t.strip_prefix("mod ").is_some_and(|r| r.trim_end().ends_with('{'))
}

/// Every `use` statement and every `crate::…` path of a file's code, outside `#[cfg(test)]`
/// modules (tests may reach across; the library may not).
fn named_paths(text: &str) -> Vec<Named> {
    let lines: Vec<&str> = text.lines().map(code_without_comment).collect();
    let mut out = Vec::new();
    let (mut depth, mut inline, mut skip_to, mut cfg_test) = (0i32, Vec::new(), None, false);
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        let braces = line.matches('{').count() as i32 - line.matches('}').count() as i32;
        let t = line.trim();
        if let Some(level) = skip_to {
            depth += braces;
            if depth <= level {
                skip_to = None;
            }
            i += 1;
            continue;
        }
        if t.starts_with("#[cfg(test)]") {
            cfg_test = true;
            i += 1;
            continue;
        }
        if cfg_test && opens_inline_module(t) {
            skip_to = Some(depth);
            depth += braces;
            cfg_test = false;
            i += 1;
            continue;
        }
        cfg_test = false;
        let reexport = t.starts_with("pub use ") || t.starts_with("pub(crate) use ");
        if reexport || t.starts_with("use ") {
            let mut statement = t.to_string();
            while !statement.contains(';') && i + 1 < lines.len() {
                i += 1;
                statement.push(' ');
                statement.push_str(lines[i].trim());
            }
            let body = statement.split_once("use ").map_or("", |(_, b)| b);
            out.push(Named { path: body.trim_end_matches(';').trim().into(), inline: inline.len(), reexport });
        } else {
            let mut rest = line;
            while let Some(at) = rest.find("crate::") {
                let tail = &rest[at..];
                let end = tail.find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':')).unwrap_or(tail.len());
                let before = rest[..at].chars().last();
                if !before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
                    out.push(Named { path: tail[..end].trim_end_matches(':').into(), inline: inline.len(), reexport });
                }
                rest = &tail[end..];
            }
        }
        if opens_inline_module(t) {
            inline.push(depth);
        }
        depth += braces;
        while inline.last().is_some_and(|&d| depth <= d) {
            inline.pop();
        }
        i += 1;
    }
    out
}

/// `a::{b, c::{d, e as f}}` → `a::b`, `a::c::d`, `a::c::e` (aliases dropped).
fn expand_use(path: &str) -> Vec<String> {
    let path: String = path.split_whitespace().collect::<Vec<_>>().join(" ");
    let Some(open) = path.find('{') else {
        return vec![path.split(" as ").next().unwrap_or("").trim().to_string()];
    };
    let (prefix, body) = (&path[..open], &path[open + 1..path.rfind('}').unwrap_or(path.len())]);
    let (mut parts, mut level, mut current) = (Vec::new(), 0, String::new());
    for c in body.chars() {
        match c {
            '{' => level += 1,
            '}' => level -= 1,
            _ => {}
        }
        if c == ',' && level == 0 {
            parts.push(std::mem::take(&mut current));
        } else {
            current.push(c);
        }
    }
    parts.push(current);
    parts.iter().filter(|p| !p.trim().is_empty()).flat_map(|p| expand_use(&format!("{prefix}{}", p.trim()))).collect()
}

/// The alias a `use` item is known by (`x::Y as Z` → `Z`, `x::Y` → `Y`).
fn alias_of(item: &str) -> String {
    let item: String = item.split_whitespace().collect::<Vec<_>>().join(" ");
    let last = item.rsplit("::").next().unwrap_or("").to_string();
    last.split(" as ").last().unwrap_or("").trim().to_string()
}

/// The crate-absolute module path of `path` named in `file` `inline` modules deep; `None` for
/// other crates, `std` and local names.
fn absolute(file: &ModuleFile, inline: usize, path: &str) -> Option<Vec<String>> {
    let mut segs: Vec<String> = path.split("::").map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect();
    if segs.last().is_some_and(|s| s == "self") {
        segs.pop();
    }
    let first = segs.first()?.clone();
    if first == "crate" {
        return Some(segs[1..].to_vec());
    }
    if first == "super" || first == "self" {
        let mut here: Vec<Option<String>> = file.module.iter().cloned().map(Some).collect();
        here.extend(std::iter::repeat_n(None, inline));
        let mut k = 0;
        while k < segs.len() && (segs[k] == "super" || segs[k] == "self") {
            if segs[k] == "super" {
                here.pop();
            }
            k += 1;
        }
        let mut out: Vec<String> = here.into_iter().flatten().collect();
        out.extend_from_slice(&segs[k..]);
        return Some(out);
    }
    if inline == 0 && file.children.contains(&first) {
        return Some(file.module.iter().cloned().chain(segs).collect());
    }
    None
}

/// The file graph: which files each file imports from, a re-export followed to the file that
/// defines the name. A folder module's `pub use` is its front door, not an import, and `mod x;`
/// declares rather than imports. A file's use of a module it is inside (its `mod.rs`: the
/// module's error type, its trait) is how a module tree is built, not a circle between peers,
/// and is left out too.
struct FileGraph {
    files: Vec<ModuleFile>,
    edges: Vec<Vec<usize>>,
}

impl FileGraph {
    fn new(sources: &[(String, String)]) -> FileGraph {
        let files: Vec<ModuleFile> =
            sources.iter().filter(|(p, _)| p != "main.rs").map(|(p, t)| ModuleFile::new(p, t)).collect();
        let mut graph = FileGraph { edges: vec![Vec::new(); files.len()], files };
        for from in 0..graph.files.len() {
            let file = &graph.files[from];
            let mut to = Vec::new();
            for named in named_paths(&file.text) {
                if named.reexport && file.folder {
                    continue;
                }
                for item in expand_use(&named.path) {
                    let Some(path) = absolute(file, named.inline, &item) else { continue };
                    let Some(target) = graph.resolve(&path, 0) else { continue };
                    let inside = graph.files[target].folder && file.module.starts_with(&graph.files[target].module);
                    if target != from && !inside && !to.contains(&target) {
                        to.push(target);
                    }
                }
            }
            graph.edges[from] = to;
        }
        graph
    }

    fn file(&self, module: &[String]) -> Option<usize> {
        self.files.iter().position(|f| f.module == module)
    }

    /// The file that defines the module path `path` names (the longest prefix that is a file),
    /// through the re-exports of folder modules.
    fn resolve(&self, path: &[String], hops: usize) -> Option<usize> {
        let (k, at) = (0..=path.len()).rev().find_map(|k| self.file(&path[..k]).map(|f| (k, f)))?;
        if k == path.len() || !self.files[at].folder || hops > 4 {
            return Some(at);
        }
        let name = &path[k];
        let folder = &self.files[at];
        let mut globs = Vec::new();
        for named in named_paths(&folder.text).into_iter().filter(|n| n.reexport && n.inline == 0) {
            for item in expand_use(&named.path) {
                let Some(target) = absolute(folder, 0, &item) else { continue };
                if target.last().is_some_and(|s| s == "*") {
                    globs.push(target[..target.len() - 1].to_vec());
                } else if alias_of(&item) == *name {
                    let mut through = target;
                    through.extend_from_slice(&path[k + 1..]);
                    return self.resolve(&through, hops + 1);
                }
            }
        }
        for glob in globs {
            let mut through = glob;
            through.extend_from_slice(&path[k..]);
            if let Some(f) = self.resolve(&through, hops + 1).filter(|&f| defines(&self.files[f].text, name)) {
                return Some(f);
            }
        }
        Some(at)
    }

    /// The strongly connected components of more than one file (Tarjan), as paths.
    fn cycles(&self) -> Vec<Vec<String>> {
        struct Walk<'g> {
            graph: &'g FileGraph,
            index: Vec<Option<usize>>,
            low: Vec<usize>,
            stack: Vec<usize>,
            on_stack: Vec<bool>,
            next: usize,
            found: Vec<Vec<String>>,
        }
        fn visit(w: &mut Walk, v: usize) {
            w.index[v] = Some(w.next);
            w.low[v] = w.next;
            w.next += 1;
            w.stack.push(v);
            w.on_stack[v] = true;
            for &u in &w.graph.edges[v] {
                match w.index[u] {
                    None => {
                        visit(w, u);
                        w.low[v] = w.low[v].min(w.low[u]);
                    }
                    Some(i) if w.on_stack[u] => w.low[v] = w.low[v].min(i),
                    Some(_) => {}
                }
            }
            if Some(w.low[v]) == w.index[v] {
                let mut component = Vec::new();
                while let Some(u) = w.stack.pop() {
                    w.on_stack[u] = false;
                    component.push(w.graph.files[u].path.clone());
                    if u == v {
                        break;
                    }
                }
                if component.len() > 1 {
                    component.sort();
                    w.found.push(component);
                }
            }
        }
        let n = self.files.len();
        let mut w = Walk {
            graph: self,
            index: vec![None; n],
            low: vec![0; n],
            stack: Vec::new(),
            on_stack: vec![false; n],
            next: 0,
            found: Vec::new(),
        };
        for v in 0..n {
            if w.index[v].is_none() {
                visit(&mut w, v);
            }
        }
        w.found.sort();
        w.found
    }
}

/// Whether `text` defines (or re-exports) an item called `name`.
fn defines(text: &str, name: &str) -> bool {
    ["struct", "enum", "fn", "type", "trait", "const", "static", "mod", "use"].iter().any(|kind| {
        text.lines().any(|l| {
            let code = code_without_comment(l);
            code.contains(&format!("{kind} ")) && {
                let after = code.split_once(&format!("{kind} ")).map_or("", |(_, a)| a);
                if *kind == "use" {
                    after.split(|c: char| !(c.is_alphanumeric() || c == '_')).any(|w| w == name)
                } else {
                    after.split(|c: char| !(c.is_alphanumeric() || c == '_')).next() == Some(name)
                }
            }
        })
    })
}

#[test]
fn no_files_import_each_other_in_a_circle() {
    let cycles = FileGraph::new(&sources("")).cycles();
    assert!(cycles.is_empty(), "files that import each other (move what they share into a leaf): {cycles:#?}");
}

#[test]
fn the_circle_check_sees_circles() {
    let files = |list: &[(&str, &str)]| -> Vec<(String, String)> {
        list.iter().map(|(p, t)| (p.to_string(), t.to_string())).collect()
    };
    // Two files through `use super::`, three through paths in code.
    let two = files(&[
        ("lib.rs", "pub mod a;\npub mod d;"),
        ("a/mod.rs", "pub mod b;\npub mod c;"),
        ("a/b.rs", "use super::c::X;\npub struct Y;"),
        ("a/c.rs", "use crate::a::{\n    b::Y,\n};\npub struct X;"),
        ("d/mod.rs", "mod e;\nmod f;\nmod g;"),
        ("d/e.rs", "fn x() { crate::d::f::go() }"),
        ("d/f.rs", "pub fn go() { crate::d::g::go() }"),
        ("d/g.rs", "pub fn go() { let _ = crate::d::e::x; }"),
    ]);
    assert_eq!(
        FileGraph::new(&two).cycles(),
        [vec!["a/b.rs".to_string(), "a/c.rs".into()], vec!["d/e.rs".into(), "d/f.rs".into(), "d/g.rs".into()]]
    );
    // Through a folder's re-exports (`pub use`) to the files that define the names: a circle.
    let reexported = files(&[
        ("lib.rs", "pub mod h;"),
        ("h/mod.rs", "mod i;\nmod j;\npub use i::I;\npub use j::*;"),
        ("h/i.rs", "use super::J;\npub struct I;"),
        ("h/j.rs", "use crate::h::I;\npub struct J;"),
    ]);
    assert_eq!(FileGraph::new(&reexported).cycles(), [vec!["h/i.rs".to_string(), "h/j.rs".into()]]);
    // Not circles: a child using its module's error type, a folder re-exporting its children,
    // and tests reaching across.
    let fine = files(&[
        ("lib.rs", "pub mod k;"),
        ("k/mod.rs", "mod l;\nmod m;\nuse l::run;\npub use m::M;\npub enum KError {}"),
        ("k/l.rs", "use super::KError;\nuse super::M;\npub fn run() {}"),
        ("k/m.rs", "pub struct M;\n#[cfg(test)]\nmod tests {\n    use crate::k::l::run;\n}"),
    ]);
    assert!(FileGraph::new(&fine).cycles().is_empty(), "{:?}", FileGraph::new(&fine).cycles());
}
