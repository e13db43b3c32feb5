//! The shape of the top crate: no two of its modules (files of `src/`) import each other,
//! directly or in a loop. A module's imports are the `crate::` and `super::` paths in its code
//! (comments and test modules left out); each names the deepest module it reaches.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

type Module = Vec<String>;

/// Every `.rs` file under `dir`, as its module path (`experiment3::report` for
/// `experiment3/report/mod.rs`).
fn modules(dir: &Path, prefix: &[String], out: &mut BTreeMap<Module, String>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_stem().unwrap().to_str().unwrap().to_owned();
        if path.is_dir() {
            let mut p = prefix.to_vec();
            p.push(name);
            modules(&path, &p, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            let mut m = prefix.to_vec();
            if !matches!(name.as_str(), "mod" | "lib" | "main") {
                m.push(name);
            }
            out.insert(m, std::fs::read_to_string(&path).unwrap());
        }
    }
}

/// The code of a file without comments and without its `#[cfg(test)] mod tests`.
fn code(text: &str) -> String {
    let text = match text.find("#[cfg(test)]\nmod tests") {
        Some(i) => &text[..i],
        None => text,
    };
    text.lines().map(|l| l.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n")
}

fn ident(s: &str) -> (&str, &str) {
    let end = s.find(|c: char| !(c.is_alphanumeric() || c == '_')).unwrap_or(s.len());
    (&s[..end], &s[end..])
}

/// The paths after each `crate::` or `super::` in `code`, resolved from module `m`: every path
/// a brace group names counts on its own.
fn imports(m: &Module, code: &str) -> Vec<Module> {
    let mut out = Vec::new();
    for (at, _) in code.match_indices("::") {
        let head = &code[..at];
        let word_before =
            |n: usize| head[..head.len() - n].ends_with(|c: char| c.is_alphanumeric() || c == '_' || c == ':');
        let mut base = if head.ends_with("crate") && !word_before(5) {
            Vec::new()
        } else if head.ends_with("super") && !word_before(5) {
            m[..m.len().saturating_sub(1)].to_vec()
        } else {
            continue;
        };
        let mut rest = &code[at + 2..];
        loop {
            if let Some(r) = rest.strip_prefix("super::") {
                base.pop();
                rest = r;
                continue;
            }
            if rest.starts_with('{') {
                let close = rest.find('}').unwrap_or(rest.len());
                for item in rest[1..close].split(',') {
                    let (name, _) = ident(item.trim());
                    let mut p = base.clone();
                    p.push(name.to_owned());
                    out.push(p);
                }
                break;
            }
            let (name, after) = ident(rest);
            if name.is_empty() {
                out.push(base.clone());
                break;
            }
            base.push(name.to_owned());
            match after.strip_prefix("::") {
                Some(r) => rest = r,
                None => {
                    out.push(base.clone());
                    break;
                }
            }
        }
    }
    out
}

/// The deepest module of `all` that `path` lies in.
fn module_of(path: &Module, all: &BTreeMap<Module, String>) -> Module {
    (0..=path.len()).rev().map(|k| path[..k].to_vec()).find(|p| all.contains_key(p)).unwrap_or_default()
}

/// A loop of imports through `m`, if any (depth first).
fn find_loop(
    m: &Module,
    edges: &BTreeMap<Module, BTreeSet<Module>>,
    done: &mut BTreeSet<Module>,
    path: &mut Vec<Module>,
) -> Option<Vec<Module>> {
    if let Some(i) = path.iter().position(|p| p == m) {
        return Some(path[i..].to_vec());
    }
    if !done.insert(m.clone()) {
        return None;
    }
    path.push(m.clone());
    for next in &edges[m] {
        if let Some(l) = find_loop(next, edges, done, path) {
            return Some(l);
        }
    }
    path.pop();
    None
}

fn edges_of(all: &BTreeMap<Module, String>) -> BTreeMap<Module, BTreeSet<Module>> {
    all.iter()
        .map(|(m, text)| {
            let deps = imports(m, &code(text)).iter().map(|p| module_of(p, all)).filter(|d| d != m).collect();
            (m.clone(), deps)
        })
        .collect()
}

#[test]
fn no_two_modules_of_src_import_each_other() {
    let mut all = BTreeMap::new();
    modules(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"), &[], &mut all);
    assert!(all.len() > 20, "{} modules found", all.len());
    let edges = edges_of(&all);
    // The check sees imports: experiment 3's stages import its planning.
    let planning = vec!["experiment3".to_owned(), "planning".to_owned()];
    assert!(edges[&vec!["experiment3".to_owned(), "stages".to_owned()]].contains(&planning));
    let mut done = BTreeSet::new();
    for m in all.keys() {
        if let Some(l) = find_loop(m, &edges, &mut done, &mut Vec::new()) {
            let names: Vec<String> = l.iter().map(|m| m.join("::")).collect();
            panic!("modules that import each other in a loop: {}", names.join(" -> "));
        }
    }
}

#[test]
fn the_loop_check_finds_a_loop() {
    let all: BTreeMap<Module, String> = [
        (vec![], "mod a; mod b;".to_owned()),
        (vec!["a".to_owned()], "use crate::b::thing;".to_owned()),
        (vec!["b".to_owned()], "use super::{a::other, c};\n// crate::c in a comment".to_owned()),
    ]
    .into_iter()
    .collect();
    let edges = edges_of(&all);
    assert_eq!(edges[&vec!["b".to_owned()]], BTreeSet::from([vec!["a".to_owned()], vec![]]));
    let found = find_loop(&vec!["a".to_owned()], &edges, &mut BTreeSet::new(), &mut Vec::new());
    assert_eq!(found, Some(vec![vec!["a".to_owned()], vec!["b".to_owned()]]));
}
