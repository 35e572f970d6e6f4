//! File-system helpers shared by every writer.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// The temporary name used while `path` is being written: hidden, in the same folder (so the rename is atomic).
fn temporary_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "output".into());
    path.with_file_name(format!(".{name}.partial-{}", std::process::id()))
}

/// Write `path` through `fill`, so that readers only ever see the complete file: the bytes go to a temporary file in
/// the same folder, which is flushed, synced and renamed into place. On any error the temporary file is removed and
/// `path` is left as it was. The error names `path` (callers need not add it).
pub fn write_atomically(path: &Path, fill: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>) -> std::io::Result<()> {
    write_unnamed(path, fill).map_err(|e| std::io::Error::new(e.kind(), format!("cannot write {}: {e}", path.display())))
}

/// [`write_atomically`] for writers whose own error type already carries the path (artifacts, scenes).
pub(crate) fn write_unnamed(path: &Path, fill: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>) -> std::io::Result<()> {
    let tmp = temporary_path(path);
    let result = (|| {
        let mut w = BufWriter::with_capacity(1 << 20, File::create(&tmp)?);
        fill(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Make `to` a file with `from`'s bytes, atomically (see [`write_atomically`]): a hard link where the file system
/// allows one (no bytes copied, no space used: every writer replaces its file by a rename, so the two names never
/// see each other's later writes), else a copy. On any error `to` is left as it was; the error names both files.
pub fn link_or_copy_atomically(from: &Path, to: &Path) -> std::io::Result<()> {
    let named = |e: std::io::Error| std::io::Error::new(e.kind(), format!("cannot copy {} to {}: {e}", from.display(), to.display()));
    let tmp = temporary_path(to);
    let _ = std::fs::remove_file(&tmp);
    if std::fs::hard_link(from, &tmp).is_ok() {
        let renamed = std::fs::rename(&tmp, to);
        // Gone after a rename, except where `to` already was this file (POSIX's rename then does nothing).
        let _ = std::fs::remove_file(&tmp);
        return renamed.map_err(named);
    }
    let mut source = File::open(from).map_err(named)?;
    write_unnamed(to, |w| std::io::copy(&mut source, w).map(drop)).map_err(named)
}

/// Write `text` to `path` atomically (see [`write_atomically`]).
pub fn write_text_atomically(path: &Path, text: &str) -> std::io::Result<()> {
    write_atomically(path, |w| std::io::Write::write_all(w, text.as_bytes()))
}

/// [`write_text_atomically`] unless `path` already holds exactly `text` (its time then stays as it was, so a stage
/// record's size-and-time shortcut still applies).
pub fn write_text_if_changed(path: &Path, text: &str) -> std::io::Result<()> {
    if std::fs::read_to_string(path).ok().as_deref() == Some(text) {
        return Ok(());
    }
    write_text_atomically(path, text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_linked_or_copied_file_has_the_bytes_and_a_failed_one_leaves_the_target_alone() {
        let d = std::env::temp_dir().join(format!("aha-fsutil-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let (a, b) = (d.join("a.bin"), d.join("b.bin"));
        std::fs::write(&a, b"track").unwrap();
        std::fs::write(&b, b"old").unwrap();
        link_or_copy_atomically(&a, &b).unwrap();
        assert_eq!(std::fs::read(&b).unwrap(), b"track");
        // The source rewritten as every writer does (a rename): the copy keeps its bytes.
        write_text_atomically(&a, "new").unwrap();
        assert_eq!(std::fs::read(&b).unwrap(), b"track");
        // Onto itself: unchanged.
        link_or_copy_atomically(&a, &a).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), b"new");
        // A missing source: the target stays, no temporary file is left, the message names both files.
        let e = link_or_copy_atomically(&d.join("gone.bin"), &b).unwrap_err().to_string();
        assert!(e.contains("gone.bin") && e.contains("b.bin"), "{e}");
        assert_eq!(std::fs::read(&b).unwrap(), b"track");
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 2);
        let _ = std::fs::remove_dir_all(&d);
    }
}
