//! The layout's invariants, checked on the source itself (ARCHITECTURE.md, "Invariants"):
//! no import circle between the files of `src/`, and the layers only point down.
//!
//! An import circle is two or more files that reach each other's items through
//! `crate::`/`super::`/`self::` paths, directly or through others. A path is followed to the
//! file that defines what it names: through the module files it passes and through the
//! `pub use` re-exports of the module it ends in, so that `crate::log::LogError` reaches
//! `src/log/error.rs`, not `src/log/mod.rs`.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// One source file of the library crate.
struct SourceFile {
    /// The module path from the crate root (`[]` for lib.rs).
    module: Vec<String>,
    /// Paths it names, made absolute, each with the line it is on.
    paths: Vec<(Vec<String>, usize)>,
    /// `pub use` re-exports at the file's top level: name → absolute path.
    reexports: BTreeMap<String, Vec<String>>,
    /// Glob re-exports (`pub use x::*`) at the top level: absolute module paths.
    glob_reexports: Vec<Vec<String>>,
    /// Crates and modules named as the first segment of any path (`tokio::spawn`).
    roots: BTreeSet<String>,
}

#[derive(Clone, Debug, PartialEq)]
enum Token {
    Ident(String),
    PathSep,
    Open,
    Close,
    OpenParen,
    CloseParen,
    Comma,
    Semi,
    Star,
    Other,
}

/// Identifiers, `::` and the punctuation a use-tree needs; comments, strings and character
/// literals removed. Each token carries its line.
fn tokenize(text: &str) -> Vec<(Token, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let (mut i, mut line) = (0, 1);
    while i < b.len() {
        let c = b[i];
        let next = b.get(i + 1).copied().unwrap_or(0);
        match c {
            b'\n' => {
                line += 1;
                i += 1;
            }
            b'/' if next == b'/' => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            }
            b'/' if next == b'*' => {
                let mut depth = 0;
                while i < b.len() {
                    if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                        depth += 1;
                        i += 2;
                    } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
                        depth -= 1;
                        i += 2;
                        if depth == 0 {
                            break;
                        }
                    } else {
                        line += usize::from(b[i] == b'\n');
                        i += 1;
                    }
                }
            }
            b'r' if next == b'#' || next == b'"' => {
                // A raw string (r"…", r#"…"#) or a raw identifier (r#type).
                let mut j = i + 1;
                let mut hashes = 0;
                while j < b.len() && b[j] == b'#' {
                    hashes += 1;
                    j += 1;
                }
                if b.get(j) == Some(&b'"') {
                    j += 1;
                    loop {
                        if j >= b.len() {
                            break;
                        }
                        if b[j] == b'"' && b[j + 1..].iter().take(hashes).all(|&h| h == b'#') {
                            j += 1 + hashes;
                            break;
                        }
                        line += usize::from(b[j] == b'\n');
                        j += 1;
                    }
                    out.push((Token::Other, line));
                    i = j;
                } else {
                    i = j;
                }
            }
            b'"' => {
                i += 1;
                while i < b.len() && b[i] != b'"' {
                    if b[i] == b'\\' {
                        i += 1;
                    }
                    line += usize::from(b.get(i) == Some(&b'\n'));
                    i += 1;
                }
                i += 1;
                out.push((Token::Other, line));
            }
            b'\'' => {
                // A character literal ('a', '\n', '\u{..}') or a lifetime ('a).
                let close = if next == b'\\' {
                    b[i + 2..]
                        .iter()
                        .position(|&x| x == b'\'')
                        .map(|p| i + 2 + p)
                } else if b.get(i + 2) == Some(&b'\'') {
                    Some(i + 2)
                } else {
                    None
                };
                i = close.map_or(i + 1, |p| p + 1);
                out.push((Token::Other, line));
            }
            b':' if next == b':' => {
                out.push((Token::PathSep, line));
                i += 2;
            }
            b'{' | b'}' | b'(' | b')' | b',' | b';' | b'*' => {
                let t = match c {
                    b'{' => Token::Open,
                    b'}' => Token::Close,
                    b'(' => Token::OpenParen,
                    b')' => Token::CloseParen,
                    b',' => Token::Comma,
                    b';' => Token::Semi,
                    _ => Token::Star,
                };
                out.push((t, line));
                i += 1;
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                let start = i;
                while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                    i += 1;
                }
                out.push((Token::Ident(text[start..i].to_string()), line));
            }
            b'0'..=b'9' => {
                while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_' || b[i] == b'.')
                {
                    i += 1;
                }
                out.push((Token::Other, line));
            }
            _ => {
                if !c.is_ascii_whitespace() {
                    out.push((Token::Other, line));
                }
                i += 1;
            }
        }
    }
    out
}

/// A use-tree's paths (`a::{b, c::d as e, f::*}`) from `tokens[*i]` to its end; each path
/// with the name it binds (`None` for a glob).
fn use_tree(tokens: &[(Token, usize)], i: &mut usize, prefix: &[String]) -> Vec<UsePath> {
    let mut path = prefix.to_vec();
    let mut out = Vec::new();
    while *i < tokens.len() {
        match &tokens[*i].0 {
            Token::Ident(s) if s == "as" => {
                *i += 1;
                if let Some((Token::Ident(alias), _)) = tokens.get(*i) {
                    *i += 1;
                    out.push(UsePath {
                        path: path.clone(),
                        binds: Some(alias.clone()),
                    });
                }
                return out;
            }
            Token::Ident(s) => {
                path.push(s.clone());
                *i += 1;
            }
            Token::PathSep => *i += 1,
            Token::Star => {
                *i += 1;
                out.push(UsePath { path, binds: None });
                return out;
            }
            Token::Open => {
                *i += 1;
                loop {
                    out.extend(use_tree(tokens, i, &path));
                    match tokens.get(*i).map(|t| &t.0) {
                        Some(Token::Comma) => *i += 1,
                        Some(Token::Close) => {
                            *i += 1;
                            return out;
                        }
                        _ => return out,
                    }
                    if let Some(Token::Close) = tokens.get(*i).map(|t| &t.0) {
                        *i += 1;
                        return out;
                    }
                }
            }
            _ => break,
        }
    }
    let binds = path.last().cloned().map(|last| {
        if last == "self" {
            path.get(path.len().wrapping_sub(2))
                .cloned()
                .unwrap_or(last)
        } else {
            last
        }
    });
    if path.last().is_some_and(|s| s == "self") {
        path.pop();
    }
    if path.len() > prefix.len() || !prefix.is_empty() {
        out.push(UsePath { path, binds });
    }
    out
}

struct UsePath {
    path: Vec<String>,
    binds: Option<String>,
}

/// `crate`, `super`, `self` and `$crate` made absolute from module `here`; `None` for a path
/// that does not start with one of them.
fn absolute(path: &[String], here: &[String]) -> Option<Vec<String>> {
    let mut base: Vec<String> = match path.first()?.as_str() {
        "crate" => Vec::new(),
        "self" => here.to_vec(),
        "super" => here.to_vec(),
        _ => return None,
    };
    let mut rest = &path[1..];
    if path[0] == "super" {
        base.pop();
        while rest.first().is_some_and(|s| s == "super") {
            base.pop();
            rest = &rest[1..];
        }
    }
    base.extend(rest.iter().cloned());
    Some(base)
}

fn scan(file_module: Vec<String>, text: &str) -> SourceFile {
    let tokens = tokenize(text);
    let mut file = SourceFile {
        module: file_module.clone(),
        paths: Vec::new(),
        reexports: BTreeMap::new(),
        glob_reexports: Vec::new(),
        roots: BTreeSet::new(),
    };
    // Inline modules (`mod tests { … }`): their names and the brace depth they close at.
    let mut inline: Vec<(String, usize)> = Vec::new();
    let mut depth = 0usize;
    let mut i = 0;
    let ident = |k: usize| match tokens.get(k) {
        Some((Token::Ident(s), _)) => Some(s.as_str()),
        _ => None,
    };
    while i < tokens.len() {
        let here: Vec<String> = file_module
            .iter()
            .cloned()
            .chain(inline.iter().map(|(m, _)| m.clone()))
            .collect();
        let line = tokens[i].1;
        match &tokens[i].0 {
            Token::Open => {
                depth += 1;
                i += 1;
            }
            Token::Close => {
                if inline.last().is_some_and(|(_, d)| *d == depth) {
                    inline.pop();
                }
                depth = depth.saturating_sub(1);
                i += 1;
            }
            Token::Ident(s)
                if s == "mod" && tokens.get(i + 2).map(|t| &t.0) == Some(&Token::Open) =>
            {
                if let Some(name) = ident(i + 1) {
                    depth += 1;
                    inline.push((name.to_string(), depth));
                }
                i += 3;
            }
            Token::Ident(s)
                if s == "pub" && tokens.get(i + 1).map(|t| &t.0) == Some(&Token::OpenParen) =>
            {
                // Visibility paths (`pub(in crate::x)`) reach nothing.
                i += 2;
                while i < tokens.len() && tokens[i].0 != Token::CloseParen {
                    i += 1;
                }
                i += 1;
            }
            Token::Ident(s) if s == "use" => {
                let public =
                    i > 0 && (ident(i - 1) == Some("pub") || tokens[i - 1].0 == Token::CloseParen);
                i += 1;
                for u in use_tree(&tokens, &mut i, &[]) {
                    if let Some(first) = u.path.first() {
                        file.roots.insert(first.clone());
                    }
                    // A bare path at the top of lib.rs or mod.rs names a child module.
                    let abs = absolute(&u.path, &here).or_else(|| {
                        (u.path.len() > 1 && !is_external(&u.path[0]))
                            .then(|| here.iter().cloned().chain(u.path.iter().cloned()).collect())
                    });
                    let Some(abs) = abs else { continue };
                    if public && inline.is_empty() {
                        match &u.binds {
                            Some(name) => {
                                file.reexports.insert(name.clone(), abs.clone());
                            }
                            None => file.glob_reexports.push(abs.clone()),
                        }
                    }
                    if absolute(&u.path, &here).is_some() {
                        file.paths.push((abs, line));
                    }
                }
            }
            Token::Ident(s) => {
                let preceded_by_sep = i > 0 && tokens[i - 1].0 == Token::PathSep;
                if !preceded_by_sep && tokens.get(i + 1).map(|t| &t.0) == Some(&Token::PathSep) {
                    file.roots.insert(s.clone());
                    let mut path = vec![s.clone()];
                    let mut j = i + 1;
                    while tokens.get(j).map(|t| &t.0) == Some(&Token::PathSep) {
                        match ident(j + 1) {
                            Some(seg) => path.push(seg.to_string()),
                            None => break,
                        }
                        j += 2;
                    }
                    if let Some(abs) = absolute(&path, &here) {
                        file.paths.push((abs, line));
                    }
                    i = j;
                } else {
                    i += 1;
                }
            }
            _ => i += 1,
        }
    }
    file
}

/// Names that start a path outside the crate (the standard library and dependencies).
fn is_external(first: &str) -> bool {
    matches!(first, "std" | "core" | "alloc")
        || first.chars().next().is_some_and(|c| c.is_uppercase())
}

/// Every `.rs` file of the library crate under `src/` (the binary's `main.rs` is its own crate).
fn library_files() -> BTreeMap<PathBuf, SourceFile> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut out = BTreeMap::new();
    let mut stack = vec![root.clone()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).expect("src/ is readable") {
            let path = entry.expect("a directory entry").path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(&root).expect("under src/").to_path_buf();
                if rel == Path::new("main.rs") {
                    continue;
                }
                let mut module: Vec<String> = rel
                    .with_extension("")
                    .iter()
                    .map(|s| s.to_string_lossy().into_owned())
                    .collect();
                if module.last().is_some_and(|m| m == "mod" || m == "lib") {
                    module.pop();
                }
                let text = std::fs::read_to_string(&path).expect("a UTF-8 source file");
                out.insert(rel, scan(module, &text));
            }
        }
    }
    out
}

/// The file that defines what `path` names, following module files and re-exports.
fn resolve(
    files: &BTreeMap<PathBuf, SourceFile>,
    by_module: &BTreeMap<Vec<String>, PathBuf>,
    path: &[String],
    hops: usize,
) -> Option<PathBuf> {
    let (len, file) = (0..=path.len())
        .rev()
        .find_map(|n| by_module.get(&path[..n]).map(|f| (n, f)))?;
    let rest = &path[len..];
    if hops < 8
        && let Some(name) = rest.first()
    {
        let src = &files[file];
        if let Some(target) = src.reexports.get(name) {
            let mut next = target.clone();
            next.extend(rest[1..].iter().cloned());
            if let Some(found) = resolve(files, by_module, &next, hops + 1) {
                return Some(found);
            }
        }
        for glob in &src.glob_reexports {
            let mut next = glob.clone();
            next.extend(rest.iter().cloned());
            if let Some(found) = resolve(files, by_module, &next, hops + 1)
                && found != *file
                && by_module.get(glob.as_slice()) != Some(&found)
            {
                return Some(found);
            }
        }
    }
    Some(file.clone())
}

/// file → the files it reaches, with the first line of each reach.
fn import_graph(
    files: &BTreeMap<PathBuf, SourceFile>,
) -> BTreeMap<PathBuf, BTreeMap<PathBuf, usize>> {
    let by_module: BTreeMap<Vec<String>, PathBuf> = files
        .iter()
        .map(|(p, f)| (f.module.clone(), p.clone()))
        .collect();
    files
        .iter()
        .map(|(p, f)| {
            let mut reach = BTreeMap::new();
            for (path, line) in &f.paths {
                if let Some(target) = resolve(files, &by_module, path, 0)
                    && target != *p
                {
                    reach.entry(target).or_insert(*line);
                }
            }
            (p.clone(), reach)
        })
        .collect()
}

/// Strongly connected components with more than one file (Tarjan).
fn circles(graph: &BTreeMap<PathBuf, BTreeMap<PathBuf, usize>>) -> Vec<Vec<PathBuf>> {
    struct Tarjan<'g> {
        graph: &'g BTreeMap<PathBuf, BTreeMap<PathBuf, usize>>,
        index: BTreeMap<&'g PathBuf, usize>,
        low: BTreeMap<&'g PathBuf, usize>,
        stack: Vec<&'g PathBuf>,
        on_stack: BTreeSet<&'g PathBuf>,
        out: Vec<Vec<PathBuf>>,
    }
    impl<'g> Tarjan<'g> {
        fn visit(&mut self, v: &'g PathBuf) {
            let n = self.index.len();
            self.index.insert(v, n);
            self.low.insert(v, n);
            self.stack.push(v);
            self.on_stack.insert(v);
            for w in self.graph[v].keys() {
                if !self.graph.contains_key(w) {
                    continue;
                }
                if !self.index.contains_key(w) {
                    self.visit(w);
                    let lw = self.low[w];
                    let lv = self.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(lw);
                } else if self.on_stack.contains(w) {
                    let iw = self.index[w];
                    let lv = self.low.get_mut(v).expect("visited");
                    *lv = (*lv).min(iw);
                }
            }
            if self.low[v] == self.index[v] {
                let mut scc = Vec::new();
                while let Some(w) = self.stack.pop() {
                    self.on_stack.remove(w);
                    scc.push(w.clone());
                    if w == v {
                        break;
                    }
                }
                if scc.len() > 1 {
                    scc.sort();
                    self.out.push(scc);
                }
            }
        }
    }
    let mut t = Tarjan {
        graph,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in graph.keys() {
        if !t.index.contains_key(v) {
            t.visit(v);
        }
    }
    t.out
}

fn describe(graph: &BTreeMap<PathBuf, BTreeMap<PathBuf, usize>>, circle: &[PathBuf]) -> String {
    let mut s = String::new();
    for a in circle {
        for (b, line) in &graph[a] {
            if circle.contains(b) {
                s += &format!("\n  src/{}:{line} reaches src/{}", a.display(), b.display());
            }
        }
    }
    s
}

#[test]
fn no_two_files_of_src_reach_each_other_directly_or_through_others() {
    let files = library_files();
    assert!(
        files.len() > 50,
        "the scan found the sources ({} files)",
        files.len()
    );
    let graph = import_graph(&files);
    let found = circles(&graph);
    let text: String = found.iter().map(|c| describe(&graph, c)).collect();
    assert!(found.is_empty(), "{} import circle(s):{text}", found.len());
}

/// The scanner itself: a circle through a re-export and `super::` is found, one that is only
/// a parent declaring its child is not, and comments and strings are not paths.
#[test]
fn the_circle_finder_sees_paths_through_reexports_and_ignores_comments_and_strings() {
    let mut files = BTreeMap::new();
    let lib = "pub mod a; pub mod b; // crate::b::Y in a comment\n";
    files.insert(PathBuf::from("lib.rs"), scan(vec![], lib));
    files.insert(
        PathBuf::from("a/mod.rs"),
        scan(
            vec!["a".into()],
            "mod inner; pub use inner::X; fn f() { let s = \"crate::b::Y\"; }",
        ),
    );
    files.insert(
        PathBuf::from("a/inner.rs"),
        scan(
            vec!["a".into(), "inner".into()],
            "use crate::b::Y; pub struct X;",
        ),
    );
    files.insert(
        PathBuf::from("b.rs"),
        scan(
            vec!["b".into()],
            "pub struct Y; fn g() -> crate::a::X { todo!() }",
        ),
    );
    let graph = import_graph(&files);
    assert_eq!(
        circles(&graph),
        vec![vec![PathBuf::from("a/inner.rs"), PathBuf::from("b.rs")]]
    );
    files.insert(
        PathBuf::from("b.rs"),
        scan(
            vec!["b".into()],
            "pub struct Y; mod tests { use super::*; }",
        ),
    );
    assert!(circles(&import_graph(&files)).is_empty());
}

/// Files under `dir` whose paths start with any of `forbidden` (crates or crate modules).
fn reaching(files: &BTreeMap<PathBuf, SourceFile>, dir: &str, forbidden: &[&str]) -> Vec<String> {
    let mut out = Vec::new();
    for (p, f) in files {
        if !p.starts_with(dir) {
            continue;
        }
        for root in &f.roots {
            if forbidden.contains(&root.as_str()) {
                out.push(format!("src/{} names the crate {root}", p.display()));
            }
        }
        for (path, line) in &f.paths {
            if path
                .first()
                .is_some_and(|m| forbidden.contains(&m.as_str()))
            {
                out.push(format!(
                    "src/{}:{line} reaches crate::{}",
                    p.display(),
                    path.join("::")
                ));
            }
        }
    }
    out
}

const RUNTIME_CRATES: [&str; 7] = [
    "tokio",
    "sqlx",
    "axum",
    "hyper",
    "tower",
    "tower_http",
    "reqwest",
];

#[test]
fn the_core_and_the_simulator_know_no_runtime_storage_http_or_log_format() {
    let files = library_files();
    let mut forbidden = RUNTIME_CRATES.to_vec();
    forbidden.extend([
        "log",
        "store",
        "service",
        "cli",
        "experiments",
        "fleet",
        "wire",
    ]);
    let mut found = reaching(&files, "nav", &forbidden);
    found.extend(reaching(&files, "sim", &forbidden));
    assert!(found.is_empty(), "{}", found.join("\n"));
}

#[test]
fn storage_and_the_log_formats_never_reach_up_into_the_service_or_the_cli() {
    let files = library_files();
    let mut found = reaching(
        &files,
        "store",
        &["service", "cli", "axum", "hyper", "tower"],
    );
    found.extend(reaching(
        &files,
        "log",
        &["service", "cli", "store", "tokio", "sqlx", "axum"],
    ));
    found.extend(reaching(
        &files,
        "fleet",
        &["service", "cli", "store", "tokio", "sqlx", "axum"],
    ));
    assert!(found.is_empty(), "{}", found.join("\n"));
}

/// The HTTP client is the `demo` feature's: only the client commands name `reqwest`, so the
/// server built without the feature carries none.
#[test]
fn only_the_client_commands_use_an_http_client() {
    let files = library_files();
    let clients = [
        Path::new("cli/demo.rs"),
        Path::new("cli/bench_scale.rs"),
        Path::new("cli/bench_abuse.rs"),
    ];
    let found: Vec<String> = reaching(&files, "", &["reqwest"])
        .into_iter()
        .filter(|line| {
            !clients
                .iter()
                .any(|c| line.starts_with(&format!("src/{}", c.display())))
        })
        .collect();
    assert!(found.is_empty(), "{}", found.join("\n"));
    assert!(
        !reaching(&files, "cli", &["reqwest"]).is_empty(),
        "the check sees the client commands' own use"
    );
}

/// The PostgreSQL statements (crates/pg-sql) are the PostgreSQL backend's alone: no other
/// file of the crate binds their plain rows, so that past `store::postgres` every record is
/// the store's own type.
#[test]
fn only_the_postgres_backend_names_its_statements_crate() {
    let files = library_files();
    let found: Vec<String> = reaching(&files, "", &["recal_pg_sql"])
        .into_iter()
        .filter(|line| !line.starts_with("src/store/postgres/"))
        .collect();
    assert!(found.is_empty(), "{}", found.join("\n"));
    assert!(
        !reaching(&files, "store/postgres", &["recal_pg_sql"]).is_empty(),
        "the check sees the backend's own use"
    );
}
