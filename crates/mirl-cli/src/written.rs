//! What a command wrote: every file under its folder that changed since
//! it started, so each command names every file it made (issue 41: `exp
//! personalise` wrote nine and named five). Read off the folder rather than
//! kept by hand, so a file a study adds is named without a change here.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

/// The start of a command, for [`Written::print`].
#[derive(Debug, Clone, Copy)]
pub struct Written {
    since: SystemTime,
}

/// File times may run a little behind the clock a command read at its
/// start (the kernel's coarse clock); a file older than this margin before
/// the start was not written by it.
const CLOCK_MARGIN: Duration = Duration::from_secs(1);

impl Written {
    /// Now: files written from here on are the command's.
    pub fn start() -> Written {
        Written { since: SystemTime::now() }
    }

    /// Every file under `dir` modified since the start, sorted, as paths
    /// relative to `dir`.
    pub fn files(&self, dir: &Path) -> Vec<PathBuf> {
        let since = self.since.checked_sub(CLOCK_MARGIN).unwrap_or(self.since);
        let mut found = Vec::new();
        collect(dir, dir, since, &mut found);
        found.sort();
        found
    }

    /// Prints what [`Written::files`] finds: each file at the top of `dir`
    /// on a line of its own (its full path), then one line per folder below
    /// it naming its files.
    pub fn print(&self, dir: &Path) {
        self.print_where(dir, |_| true);
    }

    /// [`Written::print`] of the files `keep` keeps (a shard's own, in a
    /// folder other shards write to at the same time).
    pub fn print_where(&self, dir: &Path, keep: impl Fn(&Path) -> bool) {
        let files: Vec<PathBuf> = self.files(dir).into_iter().filter(|f| keep(f)).collect();
        for line in lines(dir, &files) {
            println!("  {line}");
        }
    }
}

fn collect(root: &Path, dir: &Path, since: SystemTime, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let path = entry.path();
        let Ok(meta) = entry.metadata() else { continue };
        if meta.is_dir() {
            collect(root, &path, since, found);
        } else if meta.modified().is_ok_and(|m| m >= since)
            && let Ok(relative) = path.strip_prefix(root)
        {
            found.push(relative.to_path_buf());
        }
    }
}

/// The lines [`Written::print`] prints for `files` (relative to `dir`).
fn lines(dir: &Path, files: &[PathBuf]) -> Vec<String> {
    let mut top = Vec::new();
    let mut folders: Vec<(PathBuf, Vec<String>)> = Vec::new();
    for file in files {
        let name = file.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        match file.parent().filter(|p| !p.as_os_str().is_empty()) {
            None => top.push(dir.join(file).display().to_string()),
            Some(parent) => match folders.iter_mut().find(|(f, _)| f == parent) {
                Some((_, names)) => names.push(name),
                None => folders.push((parent.to_path_buf(), vec![name])),
            },
        }
    }
    top.into_iter()
        .chain(folders.into_iter().map(|(folder, names)| {
            format!("{}/: {}", dir.join(folder).display(), names.join(", "))
        }))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_at_the_top_get_a_line_each_and_a_folder_one_line() {
        let files: Vec<PathBuf> =
            ["a.md", "b.json", "seed-0/r.json", "seed-0/x.csv", "seed-1/r.json"]
                .iter()
                .map(PathBuf::from)
                .collect();
        assert_eq!(
            lines(Path::new("run"), &files),
            ["run/a.md", "run/b.json", "run/seed-0/: r.json, x.csv", "run/seed-1/: r.json"]
        );
    }

    #[test]
    fn only_files_changed_since_the_start_are_named() {
        let dir = std::env::temp_dir().join(format!("mirl-written-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("seed-0")).unwrap();
        let old = dir.join("old.txt");
        std::fs::write(&old, "before").unwrap();
        // Older than the margin: not this command's.
        let long_ago = SystemTime::now() - Duration::from_secs(60);
        std::fs::File::options().write(true).open(&old).unwrap().set_modified(long_ago).unwrap();
        let written = Written::start();
        std::fs::write(dir.join("new.md"), "after").unwrap();
        std::fs::write(dir.join("seed-0/record.json"), "{}").unwrap();
        assert_eq!(
            written.files(&dir),
            [PathBuf::from("new.md"), PathBuf::from("seed-0/record.json")]
        );
        std::fs::remove_dir_all(dir).ok();
    }
}
