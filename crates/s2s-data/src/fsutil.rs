//! File helpers: durable writes (fsync, atomic rename) and listing without following links.

use std::path::{Path, PathBuf};

use crate::DataError;

/// Files of `extension` below `dir`; symbolic links to directories are not followed (a dataset
/// is read within its own directory, and a link loop must not hang the reader).
pub(crate) fn collect_files(dir: &Path, extension: &str, out: &mut Vec<PathBuf>) -> Result<(), DataError> {
    for entry in std::fs::read_dir(dir).map_err(DataError::io(dir))? {
        let entry = entry.map_err(DataError::io(dir))?;
        let path = entry.path();
        let file_type = entry.file_type().map_err(DataError::io(&path))?;
        if file_type.is_symlink() {
            continue;
        }
        if file_type.is_dir() {
            collect_files(&path, extension, out)?;
        } else if path.extension().is_some_and(|e| e == extension) {
            out.push(path);
        }
    }
    Ok(())
}

/// All files of `extension` under `dir`, sorted.
pub fn list_files(dir: &Path, extension: &str) -> Result<Vec<PathBuf>, DataError> {
    let mut files = Vec::new();
    if dir.is_dir() {
        collect_files(dir, extension, &mut files)?;
    }
    files.sort();
    Ok(files)
}

pub(crate) fn create_parent(path: &Path) -> Result<(), DataError> {
    let parent = path.parent().expect("dataset files have parents");
    std::fs::create_dir_all(parent).map_err(DataError::io(parent))
}

pub(crate) fn sync_file(path: &Path) -> Result<(), DataError> {
    std::fs::File::open(path).and_then(|f| f.sync_all()).map_err(DataError::io(path))
}

pub(crate) fn sync_dir(path: &Path) -> Result<(), DataError> {
    std::fs::File::open(path).and_then(|f| f.sync_all()).map_err(DataError::io(path))
}

pub(crate) fn rename_synced(from: &Path, to: &Path) -> Result<(), DataError> {
    sync_file(from)?;
    std::fs::rename(from, to).map_err(DataError::io(to))?;
    sync_dir(to.parent().expect("dataset files have parents"))
}

/// Reads `path`, refusing files larger than `limit` bytes (metadata files are small; a huge one
/// is not ours to load into memory).
pub(crate) fn read_limited(path: &Path, limit: u64) -> Result<Vec<u8>, DataError> {
    let meta = std::fs::metadata(path).map_err(DataError::io(path))?;
    if meta.len() > limit {
        return Err(DataError::Corrupt {
            path: path.to_path_buf(),
            message: format!("{} bytes, more than the {limit} a metadata file may have", meta.len()),
        });
    }
    std::fs::read(path).map_err(DataError::io(path))
}

/// Writes `bytes` to `path` atomically: a temporary file, fsync, rename, fsync the directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DataError> {
    let tmp = path.with_extension(format!("{}.tmp", path.extension().and_then(|e| e.to_str()).unwrap_or("")));
    std::fs::write(&tmp, bytes).map_err(DataError::io(&tmp))?;
    rename_synced(&tmp, path)
}
