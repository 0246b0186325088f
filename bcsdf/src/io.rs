//! File output that never leaves a partial file under the final name: every writer of the
//! workspace (shards, RDMs, weights, images, charts, JSON) goes through [`write_atomic`] or
//! [`write_atomic_with`].

use std::io;
use std::path::{Path, PathBuf};

/// The temporary sibling a file is written under before the rename: `.<name>.<pid>.tmp` in the
/// destination folder (hidden, and matched by the repository's `*.tmp` ignore rule).
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// An I/O error of the same kind whose message starts with `what` (which names the path).
fn named(e: io::Error, what: String) -> io::Error {
    io::Error::new(e.kind(), format!("{what}: {e}"))
}

/// Writes `bytes` to `path` through a temporary sibling and a rename (see [`write_atomic_with`]).
/// Errors name the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_atomic_with(path, |tmp| {
        std::fs::write(tmp, bytes).map_err(|e| named(e, format!("cannot write {}", path.display())))
    })
}

/// Creates the missing parent folders of `path`, lets `write` fill the [`temp_path`] of `path`,
/// then renames it onto `path`. On failure the temporary file is removed and nothing is left under
/// the final name; `write`'s own error is returned unchanged, the folder and rename errors name
/// their paths. For writers that want a path rather than bytes (image encoders, EXR).
pub fn write_atomic_with<E: From<io::Error>>(path: &Path, write: impl FnOnce(&Path) -> Result<(), E>) -> Result<(), E> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| named(e, format!("cannot create folder {}", dir.display())))?;
    }
    let tmp = temp_path(path);
    if let Err(e) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        named(e, format!("cannot rename {} to {}", tmp.display(), path.display())).into()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_through_a_temporary_and_leaves_nothing_behind_on_failure() {
        let dir = std::env::temp_dir().join(format!("bcsdf-io-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("sub").join("a.bin");
        write_atomic(&path, b"hello").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"hello");
        assert!(temp_path(&path).file_name().unwrap().to_string_lossy().ends_with(".tmp"));

        let failed: io::Result<()> = write_atomic_with(&dir.join("b.bin"), |tmp| {
            std::fs::write(tmp, b"half")?;
            Err(io::Error::other("encoder failed"))
        });
        assert_eq!(failed.unwrap_err().to_string(), "encoder failed");
        let names: Vec<String> =
            std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        assert_eq!(names, ["sub"]);

        // A folder where the file should go: the error names the path.
        let e = write_atomic(&dir.join("sub"), b"x").unwrap_err().to_string();
        assert!(e.starts_with(&format!("cannot rename {}", temp_path(&dir.join("sub")).display())), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
