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
