//! Reading inputs with bounds and writing outputs atomically: a file the user asked for is either
//! absent or complete, never half-written.

use std::fs;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

/// Part files larger than this are refused before parsing. A 10,000-vertex part is well under
/// 1 MiB; the limit is high enough that an oversized outline (say a million vertices) is still
/// parsed and refused with its vertex count, which says more than its byte count.
pub const MAX_PART_FILE_BYTES: u64 = 64 * 1024 * 1024;

/// Read a UTF-8 text file of at most `limit` bytes.
pub fn read_bounded_text(path: &Path, limit: u64) -> anyhow::Result<String> {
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
pub fn write_atomically(path: &Path, contents: &[u8]) -> anyhow::Result<()> {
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
    let temp: PathBuf = dir.join(temp_name);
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

/// Create the output folder (and its parents).
pub fn ensure_dir(dir: &Path) -> anyhow::Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("cannot create folder {}", dir.display()))
}

/// A folder name made from a part name: letters, digits, `-`, `_` and `.` kept, anything else
/// replaced by `_`, so a part called "../x" cannot escape the output root.
pub fn safe_folder_name(name: &str) -> String {
    let cleaned: String = name
        .trim()
        .chars()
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
pub fn write_files(folder: &Path, files: &[(&str, String)]) -> anyhow::Result<()> {
    for (name, text) in files {
        write_atomically(&folder.join(name), text.as_bytes())?;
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
