//! Output folders that never lose a user's file.
//!
//! A command writes into a folder of its own: a new one, an empty one, or one that it made
//! before, recognized by the marker file [`MARKER`], which lists every file the command wrote
//! there. Anything else is refused before any work: the current folder or a parent of it, a
//! folder that holds an input, a folder inside an input, a file, a folder holding files that
//! quadpulley did not write.
//!
//! The outputs are built in a staging folder beside the target and appear all at once: a new
//! target is the staging folder renamed; an old target of ours is swapped with it in one
//! `renameat2(RENAME_EXCHANGE)` (two renames where the file system cannot exchange) and the old
//! outputs, every file of them listed in their marker, are removed. A failure part-way leaves
//! the previous outputs as they were.

use serde::{Deserialize, Serialize};
use std::path::{Component, Path, PathBuf};

/// Name of the marker file in every output folder.
pub const MARKER: &str = ".quadpulley-output.json";

/// The marker: which command wrote the folder and every file it wrote (relative paths).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Marker {
    /// Always `"quadpulley"`.
    pub tool: String,
    /// The command: `run`, `sweep`, `merge`, or `sweep-partial` for an unfinished sweep.
    pub kind: String,
    /// What the outputs belong to (a sweep's plan hash and shard), if anything.
    #[serde(default)]
    pub key: Option<String>,
    /// Files written, relative to the folder, `/`-separated.
    #[serde(default)]
    pub files: Vec<String>,
}

impl Marker {
    /// A marker of `kind` with no files yet.
    pub fn new(kind: &str, key: Option<String>) -> Self {
        Marker {
            tool: "quadpulley".into(),
            kind: kind.into(),
            key,
            files: Vec::new(),
        }
    }
}

/// Reads the marker of `dir`, if it has a valid one (see [`read_marker_checked`]).
pub fn read_marker(dir: &Path) -> Option<Marker> {
    read_marker_checked(dir).ok().flatten()
}

/// Reads the marker of `dir`: `None` when there is none, an error naming the marker when it is
/// not ours, corrupt, or lists an entry that is not a file inside `dir` (see [`entry_inside`]):
/// such a marker is never used to delete anything.
pub fn read_marker_checked(dir: &Path) -> Result<Option<Marker>, String> {
    let p = dir.join(MARKER);
    let text = match std::fs::read_to_string(&p) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{}: cannot read: {e}", p.display())),
    };
    let corrupt = |why: String| {
        format!(
            "{}: corrupt marker ({why}): the folder holds files that quadpulley did not write, or its marker was edited; move it, or give another folder",
            p.display()
        )
    };
    let m = serde_json::from_str::<Marker>(&text)
        .map_err(|_| corrupt("not the JSON quadpulley writes".into()))?;
    if m.tool != "quadpulley" {
        return Err(corrupt(format!(
            "`tool` is {:?}, not \"quadpulley\"",
            m.tool
        )));
    }
    if let Some(f) = m.files.iter().find(|f| !entry_inside(dir, f)) {
        return Err(corrupt(format!(
            "it lists {f:?}, which is not a file inside the folder"
        )));
    }
    Ok(Some(m))
}

/// Whether `name` is one plain name: a single normal path component (no `/`, `..`, `.`,
/// absolute path, NUL, or empty name). Names read from files (run IDs) must be.
pub fn plain_name(name: &str) -> bool {
    !name.is_empty() && !name.contains(['/', '\\', '\0']) && name != "." && name != ".."
}

/// Whether `rel` is a relative, `/`-separated path of plain names (see [`plain_name`]).
pub fn relative_layout(rel: &str) -> bool {
    !rel.is_empty() && rel.split('/').all(plain_name)
}

/// Whether the marker entry `rel` names a place inside `dir`: a relative layout of plain names
/// none of whose folders is a symbolic link (which could lead out of `dir`).
pub fn entry_inside(dir: &Path, rel: &str) -> bool {
    if !relative_layout(rel) {
        return false;
    }
    let parts: Vec<&str> = rel.split('/').collect();
    let mut p = dir.to_path_buf();
    for part in &parts[..parts.len() - 1] {
        p.push(part);
        if std::fs::symlink_metadata(&p).is_ok_and(|m| !m.is_dir()) {
            return false;
        }
    }
    true
}

/// What a checked target is.
#[derive(Clone, Debug, PartialEq)]
pub enum Target {
    /// It does not exist yet.
    New,
    /// An empty folder (the user's own: it is kept, the outputs are moved into it).
    Empty,
    /// A folder of this command's earlier outputs.
    Ours(Marker),
}

/// `path` made absolute, with `.` and `..` resolved and symbolic links followed as far as
/// the path exists.
pub fn resolve(path: &Path) -> std::io::Result<PathBuf> {
    let abs = std::path::absolute(path)?;
    // canonicalize the longest existing prefix, then append the rest lexically
    let mut existing = abs.clone();
    let mut rest: Vec<std::ffi::OsString> = Vec::new();
    while !existing.exists() {
        match (existing.file_name(), existing.parent()) {
            (Some(n), Some(p)) => {
                rest.push(n.to_owned());
                existing = p.to_path_buf();
            }
            _ => break,
        }
    }
    let mut out = existing.canonicalize().unwrap_or(existing);
    for n in rest.iter().rev() {
        match Path::new(n).components().next() {
            Some(Component::ParentDir) => {
                out.pop();
            }
            Some(Component::CurDir) => {}
            _ => out.push(n),
        }
    }
    Ok(out)
}

/// Every file under `dir`, relative and `/`-separated, sorted; folders are not listed.
pub fn list_files(dir: &Path) -> std::io::Result<Vec<String>> {
    fn walk(base: &Path, d: &Path, out: &mut Vec<String>) -> std::io::Result<()> {
        for e in std::fs::read_dir(d)? {
            let e = e?;
            let p = e.path();
            if e.file_type()?.is_dir() {
                walk(base, &p, out)?;
            } else {
                let rel = p.strip_prefix(base).unwrap_or(&p);
                out.push(
                    rel.components()
                        .map(|c| c.as_os_str().to_string_lossy().into_owned())
                        .collect::<Vec<_>>()
                        .join("/"),
                );
            }
        }
        Ok(())
    }
    let mut v = Vec::new();
    walk(dir, dir, &mut v)?;
    v.sort();
    Ok(v)
}

/// Checks that a command of `kind` may write its outputs to `out`, having read `inputs`.
/// The message of a refusal says why and what to do.
pub fn check_target(out: &Path, kind: &str, inputs: &[&Path]) -> Result<Target, String> {
    let shown = out.display();
    let abs = resolve(out).map_err(|e| format!("{shown}: cannot resolve the path: {e}"))?;
    if abs.file_name().is_none() || abs.parent().is_none() {
        return Err(format!(
            "{shown}: refusing to write outputs to the root of the file system"
        ));
    }
    if let Ok(cwd) = std::env::current_dir().and_then(|c| c.canonicalize())
        && cwd.starts_with(&abs)
    {
        return Err(format!(
            "{shown}: refusing to write outputs to the current folder or one of its parents; give a folder of their own, e.g. --out out/{kind}"
        ));
    }
    for input in inputs {
        let Ok(inp) = resolve(input) else { continue };
        if inp.starts_with(&abs) {
            return Err(format!(
                "{shown}: refusing to write outputs here, it holds the input {}; give another folder",
                input.display()
            ));
        }
        if inp.is_dir() && abs.starts_with(&inp) {
            return Err(format!(
                "{shown}: refusing to write outputs inside the input {}; give another folder",
                input.display()
            ));
        }
    }
    let meta = match std::fs::symlink_metadata(&abs) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Target::New),
        Err(e) => return Err(format!("{shown}: cannot write the output folder: {e}")),
        Ok(m) => m,
    };
    if !meta.is_dir() {
        return Err(format!(
            "{shown}: exists and is not a folder; give a folder for the outputs"
        ));
    }
    let files = list_files(&abs).map_err(|e| format!("{shown}: cannot read: {e}"))?;
    let nonempty = std::fs::read_dir(&abs)
        .map_err(|e| format!("{shown}: cannot read: {e}"))?
        .next()
        .is_some();
    if !nonempty {
        return Ok(Target::Empty);
    }
    let Some(marker) = read_marker_checked(&abs)? else {
        return Err(format!(
            "{shown}: holds files that quadpulley did not write (first: {}); give a new or empty folder",
            files.first().map_or("a folder", |s| s.as_str())
        ));
    };
    if marker.kind != kind {
        return Err(format!(
            "{shown}: holds the outputs of `quadpulley {}`, not of `quadpulley {kind}`; give another folder",
            marker.kind
        ));
    }
    foreign_file(&abs, &marker, &files)?;
    Ok(Target::Ours(marker))
}

/// Refuses when `files` (of `dir`) has one that `marker` does not list.
fn foreign_file(dir: &Path, marker: &Marker, files: &[String]) -> Result<(), String> {
    let own: std::collections::HashSet<&str> = marker.files.iter().map(|s| s.as_str()).collect();
    if let Some(f) = files
        .iter()
        .find(|f| *f != MARKER && !own.contains(f.as_str()))
    {
        return Err(format!(
            "{}: holds `{f}`, which quadpulley did not write; move it, or give another folder",
            dir.display()
        ));
    }
    Ok(())
}

/// Name of the file inside every staging folder that says whose it is: only a folder holding
/// it (and naming a process that is gone) is ever removed as a killed command's staging.
pub const STAGING_MARKER: &str = ".quadpulley-staging.json";

/// What [`STAGING_MARKER`] holds.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct StagingMarker {
    tool: String,
    kind: String,
    pid: u32,
    /// The absolute target folder.
    target: PathBuf,
}

/// A short hidden name beside `target` for a folder of `what` (`run`, `old`, ...): bounded in
/// length whatever the target's name (a name of 255 bytes works), distinct per target by a
/// hash of its name, per process and per call.
pub fn hidden_name(target: &Path, what: &str) -> String {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let name = target.file_name().unwrap_or_default().as_encoded_bytes();
    format!(
        ".qp-{what}-{}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed),
        &crate::provenance::fnv_hex(name)[..8]
    )
}

/// A staging folder beside a target; removed when dropped uncommitted (unless kept).
#[derive(Debug)]
pub struct Staging {
    dir: PathBuf,
    target: PathBuf,
    kind: String,
    key: Option<String>,
    keep: bool,
    done: bool,
}

impl Staging {
    /// A fresh staging folder for `kind` outputs to `target` (checked by [`check_target`]).
    pub fn new(target: &Path, kind: &str, key: Option<String>) -> Result<Self, String> {
        let abs = resolve(target).map_err(|e| format!("{}: {e}", target.display()))?;
        let dir = abs.with_file_name(hidden_name(&abs, kind));
        let parent = abs.parent().unwrap_or(Path::new("/"));
        remove_stale(parent, &abs, kind);
        let cannot = |e: std::io::Error| {
            format!("{}: cannot create the output folder: {e}", target.display())
        };
        std::fs::create_dir_all(parent)
            .and_then(|_| std::fs::create_dir(&dir))
            .map_err(cannot)?;
        let staging = Staging {
            dir,
            target: abs.clone(),
            kind: kind.into(),
            key,
            keep: false,
            done: false,
        };
        let mark = StagingMarker {
            tool: "quadpulley".into(),
            kind: kind.into(),
            pid: std::process::id(),
            target: abs,
        };
        let text = serde_json::to_string_pretty(&mark).map_err(|e| cannot(e.into()))?;
        super::write_atomic(&staging.dir.join(STAGING_MARKER), text.as_bytes()).map_err(cannot)?;
        Ok(staging)
    }

    /// Adopts an existing folder (a resumable sweep's) as the staging folder; it is kept when
    /// dropped uncommitted.
    pub fn adopt(dir: PathBuf, target: &Path, kind: &str, key: Option<String>) -> Self {
        Staging {
            dir,
            target: resolve(target).unwrap_or_else(|_| target.to_path_buf()),
            kind: kind.into(),
            key,
            keep: true,
            done: false,
        }
    }

    /// The folder to write into.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// Writes the marker with every file staged, and puts the outputs in place all at once.
    /// Files named in `exclude` (relative) are removed from the staging first.
    pub fn commit(mut self, exclude: &[&str]) -> Result<(), String> {
        let t = self.target.display().to_string();
        let io = |e: std::io::Error| format!("{t}: cannot write the outputs: {e}");
        for x in exclude.iter().chain(&[STAGING_MARKER]) {
            let _ = std::fs::remove_file(self.dir.join(x));
        }
        let mut marker = Marker::new(&self.kind, self.key.clone());
        marker.files = list_files(&self.dir).map_err(io)?;
        marker.files.retain(|f| f != MARKER);
        let mut text = serde_json::to_string_pretty(&marker).map_err(|e| io(e.into()))?;
        text.push('\n');
        super::write_atomic(&self.dir.join(MARKER), text.as_bytes()).map_err(io)?;
        // what is there now (it may have changed while we worked)
        match check_target(&self.target, &self.kind, &[])? {
            Target::New => std::fs::rename(&self.dir, &self.target).map_err(io)?,
            Target::Empty => {
                // the user's empty folder stays; the outputs move in, the marker last
                for f in std::fs::read_dir(&self.dir).map_err(io)? {
                    let f = f.map_err(io)?;
                    if f.file_name() != MARKER {
                        std::fs::rename(f.path(), self.target.join(f.file_name())).map_err(io)?;
                    }
                }
                std::fs::rename(self.dir.join(MARKER), self.target.join(MARKER)).map_err(io)?;
                std::fs::remove_dir(&self.dir).map_err(io)?;
            }
            Target::Ours(old) => {
                exchange(&self.dir, &self.target).map_err(io)?;
                // self.dir now holds the old outputs: remove exactly the files they list
                remove_listed(&self.dir, &old);
            }
        }
        self.done = true;
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.done && !self.keep {
            // our own staging folder: nobody else writes into it
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// Removes the staging folders of `kind` outputs to `target` left in `parent` by a command
/// that is gone (killed part-way): folders (not links) holding a [`STAGING_MARKER`] that names
/// this target and a process that no longer runs. Anything else is left alone, whatever its
/// name.
fn remove_stale(parent: &Path, target: &Path, kind: &str) {
    let Ok(rd) = std::fs::read_dir(parent) else {
        return;
    };
    for e in rd.flatten() {
        if !e.file_name().as_encoded_bytes().starts_with(b".qp-")
            || !e.file_type().is_ok_and(|t| t.is_dir())
        {
            continue;
        }
        let Some(m) = std::fs::read_to_string(e.path().join(STAGING_MARKER))
            .ok()
            .and_then(|t| serde_json::from_str::<StagingMarker>(&t).ok())
        else {
            continue;
        };
        let alive =
            Path::new(&format!("/proc/{}", m.pid)).exists() || !Path::new("/proc/self").exists();
        if m.tool == "quadpulley" && m.kind == kind && m.target == target && !alive {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// Swaps two folders: atomically where the file system can, else by two renames.
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::ffi::OsStrExt;
        let ca = std::ffi::CString::new(a.as_os_str().as_bytes())?;
        let cb = std::ffi::CString::new(b.as_os_str().as_bytes())?;
        // SAFETY: two valid NUL-terminated paths; renameat2 reads them only.
        let rc = unsafe {
            libc::renameat2(
                libc::AT_FDCWD,
                ca.as_ptr(),
                libc::AT_FDCWD,
                cb.as_ptr(),
                libc::RENAME_EXCHANGE,
            )
        };
        if rc == 0 {
            return Ok(());
        }
        let e = std::io::Error::last_os_error();
        if !matches!(e.raw_os_error(), Some(libc::EINVAL) | Some(libc::ENOSYS)) {
            return Err(e);
        }
    }
    // fallback: b -> aside, a -> b, aside -> a
    let aside = b.with_file_name(hidden_name(b, "old"));
    std::fs::rename(b, &aside)?;
    if let Err(e) = std::fs::rename(a, b) {
        let _ = std::fs::rename(&aside, b);
        return Err(e);
    }
    std::fs::rename(&aside, a)
}

/// Removes the files `marker` lists (and the marker) from `dir`, then the folders left empty.
/// Only regular files inside `dir` are removed: an entry that is not a relative layout, that
/// leads through a link, or that is a link or a folder itself is skipped.
fn remove_listed(dir: &Path, marker: &Marker) {
    for f in marker.files.iter().map(|s| s.as_str()).chain([MARKER]) {
        let p = dir.join(f);
        if entry_inside(dir, f) && std::fs::symlink_metadata(&p).is_ok_and(|m| m.is_file()) {
            let _ = std::fs::remove_file(p);
        }
    }
    fn prune(d: &Path) {
        if let Ok(rd) = std::fs::read_dir(d) {
            for e in rd.flatten() {
                if e.file_type().is_ok_and(|t| t.is_dir()) {
                    prune(&e.path());
                }
            }
        }
        let _ = std::fs::remove_dir(d);
    }
    prune(dir);
}

/// Checks that `path` can take a summary file of a command that reads `inputs` and writes into
/// the folders `outs`: not a folder, in a folder that exists, not an input, not inside an input
/// folder or an output folder.
pub fn check_file_target_for(
    path: &Path,
    what: &str,
    inputs: &[&Path],
    outs: &[&Path],
) -> Result<(), String> {
    let shown = path.display();
    if path.is_dir() {
        return Err(format!("{what} {shown}: is a folder"));
    }
    let abs = resolve(path).map_err(|e| format!("{what} {shown}: cannot resolve the path: {e}"))?;
    match abs.parent() {
        Some(p) if p.is_dir() => {}
        _ => return Err(format!("{what} {shown}: its folder does not exist")),
    }
    for input in inputs {
        let Ok(inp) = resolve(input) else { continue };
        if inp == abs {
            return Err(format!(
                "{what} {shown}: is the input {}; it would be appended to; give another file",
                input.display()
            ));
        }
        if inp.is_dir() && abs.starts_with(&inp) {
            return Err(format!(
                "{what} {shown}: lies inside the input {}; give a file outside it",
                input.display()
            ));
        }
    }
    for out in outs {
        let Ok(o) = resolve(out) else { continue };
        if abs.starts_with(&o) {
            return Err(format!(
                "{what} {shown}: lies inside the output folder {}; give a file outside it",
                out.display()
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("qp-output-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn stage_and_commit(target: &Path, files: &[(&str, &str)]) -> Result<(), String> {
        check_target(target, "run", &[])?;
        let s = Staging::new(target, "run", None)?;
        for (f, text) in files {
            let p = s.path().join(f);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, text).unwrap();
        }
        s.commit(&[])
    }

    #[test]
    fn new_then_replaced_outputs_and_no_staging_left() {
        let d = tmp("replace");
        let out = d.join("out");
        stage_and_commit(&out, &[("a.txt", "1"), ("runs/x/b.txt", "1")]).unwrap();
        assert_eq!(std::fs::read_to_string(out.join("a.txt")).unwrap(), "1");
        stage_and_commit(&out, &[("c.txt", "2")]).unwrap();
        assert!(!out.join("a.txt").exists() && !out.join("runs").exists());
        assert_eq!(std::fs::read_to_string(out.join("c.txt")).unwrap(), "2");
        let left: Vec<_> = std::fs::read_dir(&d).unwrap().flatten().collect();
        assert_eq!(left.len(), 1, "{left:?}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn foreign_files_refused_and_kept() {
        let d = tmp("foreign");
        let out = d.join("out");
        stage_and_commit(&out, &[("a.txt", "1")]).unwrap();
        std::fs::write(out.join("notes.txt"), "mine").unwrap();
        let e = stage_and_commit(&out, &[("a.txt", "2")]).unwrap_err();
        assert!(e.contains("notes.txt"), "{e}");
        assert_eq!(
            std::fs::read_to_string(out.join("notes.txt")).unwrap(),
            "mine"
        );
        assert_eq!(std::fs::read_to_string(out.join("a.txt")).unwrap(), "1");
        let user = d.join("user");
        std::fs::create_dir_all(&user).unwrap();
        std::fs::write(user.join("x"), "").unwrap();
        assert!(check_target(&user, "run", &[]).is_err());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn empty_user_folder_is_filled_not_replaced() {
        let d = tmp("empty");
        let out = d.join("out");
        std::fs::create_dir_all(&out).unwrap();
        assert_eq!(check_target(&out, "run", &[]).unwrap(), Target::Empty);
        stage_and_commit(&out, &[("a.txt", "1")]).unwrap();
        assert!(read_marker(&out).unwrap().files == vec!["a.txt".to_string()]);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn inputs_current_folder_and_other_kinds_refused() {
        let d = tmp("inputs");
        let inp = d.join("world.toml");
        std::fs::write(&inp, "").unwrap();
        assert!(
            check_target(&d, "run", &[&inp])
                .unwrap_err()
                .contains("holds the input")
        );
        assert!(check_target(&d.join("x/.."), "run", &[&inp]).is_err());
        assert!(
            check_target(Path::new("."), "run", &[])
                .unwrap_err()
                .contains("current folder")
        );
        assert!(check_target(Path::new(".."), "run", &[]).is_err());
        assert!(
            check_target(&inp, "run", &[])
                .unwrap_err()
                .contains("not a folder")
        );
        let shard = d.join("shard");
        std::fs::create_dir_all(&shard).unwrap();
        assert!(
            check_target(&shard.join("m"), "merge", &[&shard])
                .unwrap_err()
                .contains("inside the input")
        );
        let out = d.join("out");
        stage_and_commit(&out, &[("a.txt", "1")]).unwrap();
        assert!(
            check_target(&out, "sweep", &[])
                .unwrap_err()
                .contains("quadpulley run")
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_killed_commands_staging_is_removed_by_the_next_and_nothing_else() {
        let d = tmp("stale");
        let target = resolve(&d.join("out")).unwrap();
        let staging = |name: &str, pid: u32, target: &Path| {
            let dir = d.join(name);
            std::fs::create_dir_all(&dir).unwrap();
            let m = StagingMarker {
                tool: "quadpulley".into(),
                kind: "run".into(),
                pid,
                target: target.to_path_buf(),
            };
            std::fs::write(dir.join(STAGING_MARKER), serde_json::to_string(&m).unwrap()).unwrap();
            dir
        };
        // no process has pid 4294967295
        let stale = staging(".qp-run-4294967295-0-x", u32::MAX, &target);
        let mine = staging(".qp-run-1-0-x", std::process::id(), &target);
        let other = staging(".qp-run-4294967295-1-x", u32::MAX, &d.join("other"));
        let unmarked = d.join(".qp-run-4294967295-2-x");
        std::fs::create_dir_all(&unmarked).unwrap();
        let s = Staging::new(&d.join("out"), "run", None).unwrap();
        assert!(!stale.exists());
        assert!(mine.exists() && other.exists() && unmarked.exists());
        drop(s);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn names_read_from_files_must_be_plain() {
        for ok in ["a", "0123456789abcdef", ".hidden", "a.b"] {
            assert!(plain_name(ok), "{ok}");
        }
        for bad in ["", ".", "..", "a/b", "/abs", "a\0b", "../x"] {
            assert!(!plain_name(bad), "{bad}");
        }
        assert!(relative_layout("runs/x/report.json"));
        for bad in [
            "/etc/passwd",
            "../v",
            "runs/../../v",
            "runs//x",
            "runs/./x",
            "x/",
        ] {
            assert!(!relative_layout(bad), "{bad}");
        }
        let d = tmp("layout");
        std::fs::create_dir_all(d.join("real")).unwrap();
        std::os::unix::fs::symlink(std::env::temp_dir(), d.join("link")).unwrap();
        assert!(entry_inside(&d, "real/x") && entry_inside(&d, "link"));
        assert!(!entry_inside(&d, "link/x"));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn remove_listed_removes_only_regular_files_inside() {
        let d = tmp("listed");
        let inside = d.join("in");
        std::fs::create_dir_all(&inside).unwrap();
        std::fs::write(d.join("victim"), "keep").unwrap();
        std::fs::write(inside.join("a"), "").unwrap();
        std::os::unix::fs::symlink(d.join("victim"), inside.join("ln")).unwrap();
        let mut m = Marker::new("run", None);
        m.files = vec!["../victim".into(), "a".into(), "ln".into()];
        remove_listed(&inside, &m);
        assert!(!inside.join("a").exists());
        assert!(inside.join("ln").symlink_metadata().is_ok());
        assert_eq!(std::fs::read_to_string(d.join("victim")).unwrap(), "keep");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn staging_names_are_short_whatever_the_target() {
        let long = Path::new("/x").join("n".repeat(255));
        assert!(hidden_name(&long, "falsify").len() < 64);
        assert_ne!(hidden_name(&long, "run"), hidden_name(&long, "run"));
    }

    #[test]
    fn dropped_staging_is_removed() {
        let d = tmp("drop");
        let s = Staging::new(&d.join("out"), "run", None).unwrap();
        let p = s.path().to_path_buf();
        std::fs::write(p.join("a"), "").unwrap();
        drop(s);
        assert!(!p.exists() && !d.join("out").exists());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
