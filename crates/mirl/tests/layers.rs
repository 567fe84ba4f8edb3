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
    assert!(order.len() > 10, "{order:?}");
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
