//! The layers point one way: `src/lib.rs` lists the modules from the bottom
//! up, and a module may use (`crate::name`) only those listed above it, so
//! no arrow points up (what ARCHITECTURE.md draws). Tests inside a module
//! (after its `#[cfg(test)]`) may use anything.

use std::path::{Path, PathBuf};

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The modules in the order `lib.rs` declares them.
fn declared_order() -> Vec<String> {
    let lib = std::fs::read_to_string(src().join("lib.rs")).unwrap();
    lib.lines()
        .filter_map(|l| l.trim().strip_prefix("pub mod "))
        .map(|m| m.trim_end_matches(';').to_string())
        .collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// `crate::name` paths used outside the file's tests.
fn crate_uses(text: &str) -> Vec<String> {
    let code = text.split("#[cfg(test)]").next().unwrap_or("");
    let mut uses = Vec::new();
    for (i, _) in code.match_indices("crate::") {
        let rest = &code[i + "crate::".len()..];
        let name: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
        if !name.is_empty() && !uses.contains(&name) {
            uses.push(name);
        }
    }
    uses
}

#[test]
fn every_module_uses_only_the_modules_below_it() {
    let order = declared_order();
    // A handful of folders by concern, not a flat list of files.
    assert!((5..=12).contains(&order.len()), "lib.rs declares {order:?}");
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut upward = Vec::new();
    for file in files {
        let relative = file.strip_prefix(src()).unwrap();
        let module = relative
            .components()
            .next()
            .and_then(|c| c.as_os_str().to_str())
            .map(|c| c.trim_end_matches(".rs").to_string())
            .unwrap();
        let Some(level) = order.iter().position(|m| *m == module) else {
            assert_eq!(module, "lib", "{} is not declared in lib.rs", relative.display());
            continue;
        };
        // A module's tests in a file of their own (`#[cfg(test)] mod tests;`)
        // may use anything, as tests inside a file may.
        if file.file_name().is_some_and(|n| n == "tests.rs") {
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap();
        for used in crate_uses(&text) {
            let below = order.iter().position(|m| *m == used).is_some_and(|l| l <= level);
            if !below {
                upward.push(format!("{} uses crate::{used}", relative.display()));
            }
        }
    }
    assert!(upward.is_empty(), "arrows that point up:\n{}", upward.join("\n"));
}

/// `super::name` paths used outside the file's tests (the sibling modules
/// a module reaches through its parent).
fn super_uses(text: &str) -> Vec<String> {
    let before_tests = text.split("#[cfg(test)]").next().unwrap_or("");
    // Code only: comments (doc links among them) name modules without using them.
    let code: String = before_tests
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n");
    let code = code.as_str();
    let mut uses = Vec::new();
    for (i, _) in code.match_indices("super::") {
        // `super::super::` reaches further up: not a sibling.
        if code[..i].ends_with("super::") {
            continue;
        }
        let rest = &code[i + "super::".len()..];
        let mut names: Vec<String> = Vec::new();
        if let Some(group) = rest.strip_prefix('{') {
            // `use super::{a, b::c, D}`: each first segment.
            let inner = group.split('}').next().unwrap_or("");
            names.extend(inner.split(',').map(|part| {
                part.trim().chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect()
            }));
        } else {
            names.push(rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect());
        }
        for name in names {
            if !name.is_empty() && !uses.contains(&name) {
                uses.push(name);
            }
        }
    }
    uses
}

/// Modules in the same folder that reach each other through `super::`, in
/// a circle (issue 25: `shard` and the studies did; `crate::` paths alone
/// missed it). Each folder's modules are its `.rs` files and its folders
/// with a `mod.rs`; `x/mod.rs` speaks for `x`.
fn sibling_circles(root: &Path) -> Vec<String> {
    use std::collections::BTreeMap;
    let mut files = Vec::new();
    rust_files(root, &mut files);
    // (namespace folder, module) -> modules of that folder it uses.
    let mut edges: BTreeMap<(PathBuf, String), Vec<String>> = BTreeMap::new();
    let module_of = |file: &Path| -> Option<(PathBuf, String)> {
        let parent = file.parent()?;
        let stem = file.file_stem()?.to_str()?.to_string();
        if stem == "mod" {
            let name = parent.file_name()?.to_str()?.to_string();
            Some((parent.parent()?.to_path_buf(), name))
        } else if stem == "lib" || stem == "main" {
            None
        } else {
            Some((parent.to_path_buf(), stem))
        }
    };
    let is_module = |folder: &Path, name: &str| {
        folder.join(format!("{name}.rs")).is_file() || folder.join(name).join("mod.rs").is_file()
    };
    for file in &files {
        let Some((folder, module)) = module_of(file) else { continue };
        let text = std::fs::read_to_string(file).unwrap();
        let used: Vec<String> = super_uses(&text)
            .into_iter()
            .filter(|n| *n != module && is_module(&folder, n))
            .collect();
        edges.entry((folder, module)).or_default().extend(used);
    }
    // A circle: a path from a module back to itself.
    let mut circles = Vec::new();
    for (folder, start) in edges.keys() {
        let mut stack = vec![(start.clone(), vec![start.clone()])];
        while let Some((at, path)) = stack.pop() {
            for next in edges.get(&(folder.clone(), at.clone())).into_iter().flatten() {
                if next == start {
                    let shown = folder.strip_prefix(root).unwrap_or(folder).display().to_string();
                    circles.push(format!("{shown}: {} -> {start}", path.join(" -> ")));
                } else if !path.contains(next) {
                    let mut longer = path.clone();
                    longer.push(next.clone());
                    stack.push((next.clone(), longer));
                }
            }
        }
    }
    circles
}

#[test]
fn no_two_modules_of_a_folder_reach_each_other_through_super() {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut circles = Vec::new();
    for name in ["mirl-env", "mirl", "mirl-cli", "mirl-py"] {
        let root = crates.join(name).join("src");
        if root.is_dir() {
            circles.extend(sibling_circles(&root).into_iter().map(|c| format!("{name}/src/{c}")));
        }
    }
    assert!(circles.is_empty(), "modules in a circle:\n{}", circles.join("\n"));
}

#[test]
fn a_circle_through_super_is_found() {
    // Two modules of one folder that use each other, as shard and the
    // studies did before issue 25.
    let dir = std::env::temp_dir().join(format!("mirl-layers-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("exp/study")).unwrap();
    std::fs::write(dir.join("exp/mod.rs"), "pub mod shard; pub mod study;").unwrap();
    std::fs::write(dir.join("exp/shard.rs"), "fn f() { super::study::RECORD; }").unwrap();
    std::fs::write(dir.join("exp/study/mod.rs"), "use super::{shard::{self, Shard}, Error};")
        .unwrap();
    let circles = sibling_circles(&dir);
    assert!(circles.iter().any(|c| c.contains("shard -> study -> shard")), "{circles:?}");
    std::fs::remove_dir_all(dir).ok();
}

/// Every `.rs` file of the workspace's crates (sources, tests, examples),
/// as (path from `crates/`, lines).
fn workspace_files() -> Vec<(String, usize)> {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut out = Vec::new();
    for name in ["mirl-env", "mirl", "mirl-cli", "mirl-py"] {
        for part in ["src", "tests", "examples", "benches"] {
            let dir = crates.join(name).join(part);
            if !dir.is_dir() {
                continue;
            }
            let mut files = Vec::new();
            rust_files(&dir, &mut files);
            for file in files {
                let lines = std::fs::read_to_string(&file).unwrap().lines().count();
                let shown = file.strip_prefix(&crates).unwrap().display().to_string();
                out.push((shown, lines));
            }
        }
    }
    out.sort();
    out
}

/// About a screenful of concepts: a file over this many lines mixes
/// concerns (issue 41), unless it is a numeric kernel of `nn/`.
const MOST_LINES: usize = 600;

#[test]
fn no_file_outside_the_numeric_kernels_is_over_600_lines() {
    let long: Vec<String> = workspace_files()
        .into_iter()
        .filter(|(file, lines)| !file.starts_with("mirl/src/nn/") && *lines > MOST_LINES)
        .map(|(file, lines)| format!("{file}: {lines} lines (at most {MOST_LINES}: split it)"))
        .collect();
    assert!(long.is_empty(), "{}", long.join("\n"));
}

/// Module names the library uses twice, each pair one concept seen from
/// two layers: a learner (`learn/X`) and what it does in a session
/// (`session/rules/X`); a phase's name (`base/phase`) and its training
/// (`experiment/phase`); a config section and what reads it (`config/X`);
/// each experiment's `report` and `schema` (what it writes).
fn allowed_twice(name: &str, paths: &[String]) -> bool {
    let pair = |a: &str, b: &str| {
        paths.len() == 2 && paths.contains(&a.into()) && paths.contains(&b.into())
    };
    match name {
        "a2c" | "tamer" | "infer" => {
            pair(&format!("learn/{name}"), &format!("session/rules/{name}"))
        }
        "phase" => pair("base/phase", "experiment/phase"),
        "experiment" | "session" | "personalise" | "teachers" => {
            paths.len() == 2 && paths.contains(&format!("config/{name}"))
        }
        "report" | "schema" => paths.iter().all(|p| p.ends_with(&format!("/{name}"))),
        _ => false,
    }
}

#[test]
fn no_two_modules_of_the_library_share_a_name_unless_one_is_the_others_seam() {
    use std::collections::BTreeMap;
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut by_name: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for file in files {
        let relative = file.strip_prefix(src()).unwrap().with_extension("");
        let mut module = relative.display().to_string();
        if let Some(folder) = module.strip_suffix("/mod") {
            module = folder.to_string();
        }
        let name = module.rsplit('/').next().unwrap().to_string();
        if name != "lib" && name != "tests" {
            by_name.entry(name).or_default().push(module);
        }
    }
    let clashes: Vec<String> = by_name
        .iter()
        .filter(|(name, paths)| paths.len() > 1 && !allowed_twice(name, paths))
        .map(|(name, paths)| format!("{name}: {}", paths.join(", ")))
        .collect();
    assert!(clashes.is_empty(), "modules that share a name:\n{}", clashes.join("\n"));
}
