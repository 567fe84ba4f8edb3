//! The documentation a newcomer reads stays true to the house: every
//! relative link resolves (to a file, and to a heading where it names
//! one), every repository path it quotes exists, every docs page is in
//! the book's summary, and the README stays a front page.

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The pages: the README, ARCHITECTURE.md, python/README.md and docs/.
fn pages() -> Vec<PathBuf> {
    let root = root();
    let mut pages: Vec<PathBuf> = ["README.md", "ARCHITECTURE.md", "python/README.md"]
        .iter()
        .map(|p| root.join(p))
        .filter(|p| p.is_file())
        .collect();
    let mut stack = vec![root.join("docs")];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "md") {
                pages.push(path);
            }
        }
    }
    pages.sort();
    pages
}

/// Markdown without its fenced code blocks (shell transcripts, TOML).
fn prose(text: &str) -> String {
    let mut out = String::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if !fenced {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

/// The targets of `[text](target)` links.
fn links(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (i, _) in text.match_indices("](") {
        let rest = &text[i + 2..];
        if let Some(end) = rest.find(')') {
            out.push(rest[..end].trim().to_string());
        }
    }
    out
}

/// A heading's anchor as GitHub and mdBook make it.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

fn anchors(page: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(page).unwrap_or_default();
    prose(&text)
        .lines()
        .filter_map(|l| l.strip_prefix('#'))
        .map(|l| slug(l.trim_start_matches('#')))
        .collect()
}

fn shown(page: &Path) -> String {
    page.strip_prefix(root()).unwrap_or(page).display().to_string()
}

#[test]
fn every_relative_link_in_the_docs_resolves_to_a_file_and_a_heading() {
    let mut broken = Vec::new();
    for page in pages() {
        let text = prose(&std::fs::read_to_string(&page).unwrap());
        for link in links(&text) {
            if link.contains("://") || link.starts_with("mailto:") || link.is_empty() {
                continue;
            }
            let (file, anchor) = match link.split_once('#') {
                Some((file, anchor)) => (file, Some(anchor)),
                None => (link.as_str(), None),
            };
            let target =
                if file.is_empty() { page.clone() } else { page.parent().unwrap().join(file) };
            if !target.exists() {
                broken.push(format!("{}: {link} (no such file)", shown(&page)));
            } else if let Some(anchor) = anchor
                && target.extension().is_some_and(|e| e == "md")
                && !anchors(&target).iter().any(|a| a == anchor)
            {
                broken.push(format!("{}: {link} (no heading #{anchor} there)", shown(&page)));
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

/// Paths quoted in backticks that name a place in the repository
/// (`crates/...`, `configs/...`, ...) exist: a moved file leaves no stale
/// pointer behind.
#[test]
fn every_repository_path_the_docs_quote_exists() {
    let root = root();
    let mut missing = Vec::new();
    for page in pages() {
        let text = prose(&std::fs::read_to_string(&page).unwrap());
        for (n, quoted) in text.split('`').enumerate() {
            if n % 2 == 0 {
                continue;
            }
            let starts = ["crates/", "configs/", "docs/", "scripts/", "python/"];
            if !starts.iter().any(|s| quoted.starts_with(s))
                || quoted.contains(char::is_whitespace)
                || quoted.contains(['*', '<', '{', '$'])
            {
                continue;
            }
            // `path:line` and `path::item` quote a place in a file.
            let path = quoted.split(':').next().unwrap_or(quoted).trim_end_matches(['.', ',']);
            if !root.join(path).exists() {
                missing.push(format!("{}: `{quoted}`", shown(&page)));
            }
        }
    }
    assert!(missing.is_empty(), "quoted paths that do not exist:\n{}", missing.join("\n"));
}

#[test]
fn every_docs_page_is_in_the_books_summary() {
    let root = root();
    let summary = std::fs::read_to_string(root.join("docs/SUMMARY.md")).unwrap();
    let listed = links(&summary);
    let mut absent = Vec::new();
    for page in pages() {
        let Ok(relative) = page.strip_prefix(root.join("docs")) else { continue };
        let relative = relative.display().to_string();
        if relative != "SUMMARY.md" && !relative.starts_with("spec/") && !listed.contains(&relative)
        {
            absent.push(relative);
        }
    }
    assert!(absent.is_empty(), "docs pages the book leaves out:\n{}", absent.join("\n"));
}

#[test]
fn the_readme_is_a_front_page_with_the_two_commands_first() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let lines = readme.lines().count();
    assert!(lines <= 150, "README.md has {lines} lines: a front page has about 150 at most");
    let head: String = readme.lines().take(30).collect::<Vec<_>>().join("\n");
    assert!(head.contains("reproduce"), "the first lines name the main job:\n{head}");
    assert!(head.contains("scripts/test"), "the first lines name the test command:\n{head}");
}
