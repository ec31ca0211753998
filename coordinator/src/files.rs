//! Reading inputs with bounds and writing outputs atomically: a file the user asked for is either
//! absent or complete, never half-written.

use std::fs;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

/// Something the user must fix, found before any work (exit 2): an input that cannot be read,
/// an output that cannot be written.
#[derive(Debug, thiserror::Error)]
#[error("{0:#}")]
pub struct BadInput(pub anyhow::Error);

/// Writing an output failed after the work was done (exit 1): a full disk, a vanished folder.
#[derive(Debug, thiserror::Error)]
#[error("{0:#}")]
pub struct WriteFailed(pub anyhow::Error);

/// Part files larger than this are refused before parsing. A part at the vertex cap is well under
/// 1 MiB; the limit is high enough that an oversized outline (say a million vertices) is still
/// parsed and refused with its vertex count, which says more than its byte count.
pub const MAX_PART_FILE_BYTES: u64 = 64 * 1024 * 1024;

/// Read a UTF-8 text file of at most `limit` bytes.
pub fn read_bounded_text(path: &Path, limit: u64) -> Result<String, BadInput> {
    read_bounded_text_inner(path, limit).map_err(BadInput)
}

/// Read a UTF-8 text file of at most `limit` bytes.
fn read_bounded_text_inner(path: &Path, limit: u64) -> anyhow::Result<String> {
    let file = fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut bytes = Vec::new();
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .with_context(|| format!("cannot read {}", path.display()))?;
    if bytes.len() as u64 > limit {
        bail!(
            "{} is larger than the limit of {} bytes",
            path.display(),
            limit
        );
    }
    String::from_utf8(bytes).with_context(|| format!("{} is not UTF-8 text", path.display()))
}

/// Write `contents` to `path` through a temporary file in the same folder and a rename, so that
/// readers (and a crash) see either the old file or the whole new one.
pub fn write_atomically(path: &Path, contents: &[u8]) -> Result<(), WriteFailed> {
    write_atomically_inner(path, contents).map_err(WriteFailed)
}

/// Write `contents` to `path` through a temporary file in the same folder and a rename, so that
/// readers (and a crash) see either the old file or the whole new one.
fn write_atomically_inner(path: &Path, contents: &[u8]) -> anyhow::Result<()> {
    let temp = temp_path(path)?;
    let result = (|| {
        let mut file =
            fs::File::create(&temp).with_context(|| format!("cannot create {}", temp.display()))?;
        file.write_all(contents)
            .and_then(|()| file.sync_all())
            .with_context(|| format!("cannot write {}", temp.display()))?;
        fs::rename(&temp, path).with_context(|| format!("cannot write {}", path.display()))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&temp);
    }
    result
}

/// The longest file or folder name most file systems take (bytes).
const MAX_NAME_BYTES: usize = 255;

/// Check, before any work, that files can later be created in `dir`: no name on the path is
/// too long, and `dir` (or, if it does not exist yet, the nearest folder above it that does)
/// is a folder this process can create files in. Creates nothing that stays: a probe file is
/// made and removed, and missing folders are made only when the results are written.
pub fn check_output_dir(dir: &Path) -> Result<(), BadInput> {
    check_output_dir_inner(dir).map_err(BadInput)
}

/// Check, before any work, that files can later be created in `dir`: no name on the path is
/// too long, and `dir` (or, if it does not exist yet, the nearest folder above it that does)
/// is a folder this process can create files in. Creates nothing that stays: a probe file is
/// made and removed, and missing folders are made only when the results are written.
fn check_output_dir_inner(dir: &Path) -> anyhow::Result<()> {
    check_names(dir)?;
    let existing = dir
        .ancestors()
        .filter(|a| !a.as_os_str().is_empty())
        .find(|a| a.symlink_metadata().is_ok())
        .unwrap_or(Path::new("."));
    if !existing.is_dir() {
        bail!(
            "cannot write into {}: {} is not a folder",
            dir.display(),
            existing.display()
        );
    }
    let probe = existing.join(format!(".grasp-probe-{}", std::process::id()));
    fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .with_context(|| format!("cannot write into {}", existing.display()))?;
    let _ = fs::remove_file(&probe);
    Ok(())
}

/// [`check_output_dir`] for a file's folder, and the file must not be a folder itself.
pub fn check_output_file(file: &Path) -> Result<(), BadInput> {
    check_output_file_inner(file).map_err(BadInput)
}

/// [`check_output_dir`] for a file's folder, and the file must not be a folder itself.
fn check_output_file_inner(file: &Path) -> anyhow::Result<()> {
    if file.is_dir() {
        bail!("cannot write {}: it is a folder", file.display());
    }
    if file.file_name().is_none() {
        bail!("{} is not a file path", file.display());
    }
    let dir = file
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    check_names(file)?;
    check_output_dir_inner(dir)
}

fn check_names(path: &Path) -> anyhow::Result<()> {
    if let Some(long) = path
        .components()
        .find(|c| c.as_os_str().len() > MAX_NAME_BYTES)
    {
        bail!(
            "cannot write {}: the name {:?} is longer than {MAX_NAME_BYTES} bytes",
            path.display(),
            long.as_os_str()
        );
    }
    Ok(())
}

/// Write a set of files all or nothing: each into a temporary file beside it first, and only
/// when every one is written are they renamed into place (a rename within a folder does not
/// fail for want of space). Creates the folders they need.
pub fn write_all_or_nothing(files: &[(&Path, &[u8])]) -> Result<(), WriteFailed> {
    write_all_or_nothing_inner(files).map_err(WriteFailed)
}

/// Write a set of files all or nothing: each into a temporary file beside it first, and only
/// when every one is written are they renamed into place (a rename within a folder does not
/// fail for want of space). Creates the folders they need.
fn write_all_or_nothing_inner(files: &[(&Path, &[u8])]) -> anyhow::Result<()> {
    // The one way a rename into place fails when the temporary files could be written.
    if let Some((folder, _)) = files.iter().find(|(path, _)| path.is_dir()) {
        bail!("cannot write {}: it is a folder", folder.display());
    }
    let mut written: Vec<(PathBuf, &Path)> = Vec::with_capacity(files.len());
    let result = (|| {
        for (path, contents) in files {
            let dir = path
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            ensure_dir_inner(dir)?;
            let temp = temp_path(path)?;
            written.push((temp.clone(), path));
            let mut file = fs::File::create(&temp)
                .with_context(|| format!("cannot create {}", temp.display()))?;
            file.write_all(contents)
                .and_then(|()| file.sync_all())
                .with_context(|| format!("cannot write {}", temp.display()))?;
        }
        for (temp, path) in &written {
            fs::rename(temp, path).with_context(|| format!("cannot write {}", path.display()))?;
        }
        Ok(())
    })();
    if result.is_err() {
        for (temp, _) in &written {
            let _ = fs::remove_file(temp);
        }
    }
    result
}

/// `.NAME.tmp-PID` beside `path`.
fn temp_path(path: &Path) -> anyhow::Result<PathBuf> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let file_name = path
        .file_name()
        .with_context(|| format!("{} is not a file path", path.display()))?;
    let mut temp_name = std::ffi::OsString::from(".");
    temp_name.push(file_name);
    temp_name.push(format!(".tmp-{}", std::process::id()));
    Ok(dir.join(temp_name))
}

/// Create the output folder (and its parents).
pub fn ensure_dir(dir: &Path) -> Result<(), WriteFailed> {
    ensure_dir_inner(dir).map_err(WriteFailed)
}

/// Create the output folder (and its parents).
fn ensure_dir_inner(dir: &Path) -> anyhow::Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("cannot create folder {}", dir.display()))
}

/// The longest folder name made from a part name (characters).
const MAX_FOLDER_NAME: usize = 100;

/// A folder name made from a part name: letters, digits, `-`, `_` and `.` kept, anything else
/// replaced by `_`, so a part called "../x" cannot escape the output root; at most
/// [`MAX_FOLDER_NAME`] characters.
pub fn safe_folder_name(name: &str) -> String {
    let cleaned: String = name
        .trim()
        .chars()
        .take(MAX_FOLDER_NAME)
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if cleaned.is_empty() || cleaned.chars().all(|c| c == '.') {
        "part".to_owned()
    } else {
        cleaned
    }
}

/// Write each `(name, contents)` into `folder` atomically, then say which files were written.
pub fn write_files(folder: &Path, files: &[(&str, String)]) -> Result<(), WriteFailed> {
    write_files_inner(folder, files).map_err(WriteFailed)
}

/// Write each `(name, contents)` into `folder` atomically, then say which files were written.
fn write_files_inner(folder: &Path, files: &[(&str, String)]) -> anyhow::Result<()> {
    for (name, text) in files {
        write_atomically_inner(&folder.join(name), text.as_bytes())?;
    }
    println!(
        "wrote {}",
        files
            .iter()
            .map(|(n, _)| folder.join(n).display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folder_names_cannot_escape() {
        assert_eq!(safe_folder_name("l-bracket"), "l-bracket");
        assert_eq!(safe_folder_name("../../etc"), ".._.._etc");
        assert_eq!(safe_folder_name(".."), "part");
        assert_eq!(safe_folder_name("a b/c"), "a_b_c");
        assert_eq!(safe_folder_name(&"x".repeat(300)).len(), MAX_FOLDER_NAME);
    }

    #[test]
    fn atomic_write_replaces_whole_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("x.svg");
        write_atomically(&path, b"first").expect("write");
        write_atomically(&path, b"second").expect("write");
        assert_eq!(fs::read(&path).expect("read"), b"second");
        let leftovers: Vec<_> = fs::read_dir(dir.path())
            .expect("list")
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            .collect();
        assert!(leftovers.is_empty());
    }

    #[test]
    fn output_checks_refuse_what_cannot_be_written_and_create_nothing() {
        let dir = tempfile::tempdir().expect("tempdir");
        let file = dir.path().join("a-file");
        fs::write(&file, "x").expect("write");
        assert!(check_output_dir(&dir.path().join("new/deeper")).is_ok());
        assert!(!dir.path().join("new").exists());
        let error = check_output_dir(&file.join("below")).expect_err("under a file");
        assert!(error.to_string().contains("is not a folder"), "{error}");
        let error = check_output_file(dir.path()).expect_err("a folder");
        assert!(error.to_string().contains("it is a folder"), "{error}");
        let error = check_output_dir(&dir.path().join("y".repeat(300))).expect_err("long");
        assert!(error.to_string().contains("longer than 255"), "{error}");
        let entries = fs::read_dir(dir.path()).expect("list").count();
        assert_eq!(entries, 1, "only the file made here");
    }

    #[test]
    fn a_set_that_cannot_be_written_whole_is_not_written_at_all() {
        let dir = tempfile::tempdir().expect("tempdir");
        let good = dir.path().join("out/result.json");
        let blocked = dir.path().join("blocker");
        fs::create_dir(&blocked).expect("mkdir");
        // A folder where a file should go.
        let error = write_all_or_nothing(&[(&good, b"one"), (&blocked, b"two")]);
        assert!(error.is_err());
        assert!(!good.exists());
        let made = fs::read_dir(dir.path()).expect("list").count();
        assert_eq!(made, 1, "only the blocking folder");
        write_all_or_nothing(&[(&good, b"one")]).expect("writes");
        assert_eq!(fs::read(&good).expect("read"), b"one");
    }

    #[test]
    fn bounded_read_refuses_large_and_binary_files() {
        let dir = tempfile::tempdir().expect("tempdir");
        let big = dir.path().join("big.json");
        fs::write(&big, vec![b' '; 100]).expect("write");
        assert!(read_bounded_text(&big, 50).is_err());
        assert!(read_bounded_text(&big, 100).is_ok());
        let binary = dir.path().join("bin.json");
        fs::write(&binary, [0xff, 0xfe, 0x00]).expect("write");
        assert!(read_bounded_text(&binary, 100).is_err());
    }
}
