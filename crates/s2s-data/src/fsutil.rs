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

/// Most entries a dataset's tree may hold before [`refuse_links_below`] gives up on it.
const MAX_DATASET_ENTRIES: usize = 1_000_000;

/// Refuses a dataset at `root` with a symbolic link anywhere below its root, at any depth (a
/// directory such as `meta` or `videos/<camera>` as much as a file): every path a reader or
/// writer builds below the root then stays inside it. Also refuses pipes and devices. The root
/// itself may be a link (the user's choice of where the dataset lives).
pub fn refuse_links_below(root: &Path) -> Result<(), DataError> {
    let mut pending = vec![root.to_path_buf()];
    let mut seen = 0usize;
    while let Some(dir) = pending.pop() {
        let entries = match std::fs::read_dir(&dir) {
            Ok(entries) => entries,
            Err(error) if error.kind() == std::io::ErrorKind::NotFound && dir == root => return Ok(()),
            Err(error) => return Err(DataError::io(&dir)(error)),
        };
        for entry in entries {
            let entry = entry.map_err(DataError::io(&dir))?;
            seen += 1;
            if seen > MAX_DATASET_ENTRIES {
                return Err(DataError::Corrupt {
                    path: root.to_path_buf(),
                    message: format!("more than {MAX_DATASET_ENTRIES} files and directories"),
                });
            }
            let path = entry.path();
            let kind = entry.file_type().map_err(DataError::io(&path))?;
            if kind.is_symlink() {
                return Err(DataError::Corrupt {
                    path,
                    message: "a symbolic link inside the dataset; its files are read and written only within its own directory (copy it with `cp -rL` to resolve links)".into(),
                });
            }
            if kind.is_dir() {
                pending.push(path);
            } else if !kind.is_file() {
                return Err(DataError::Corrupt { path, message: "not a plain file (a pipe, socket or device) inside the dataset".into() });
            }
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

/// Checks that `path` is a plain file of its own: not a symbolic link (which could lead out of
/// the dataset's directory), a pipe (which would block a reader) or a device (`/dev/zero` never
/// ends). Every file of a dataset is read through this check.
pub fn check_plain_file(path: &Path) -> Result<std::fs::Metadata, DataError> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(meta) => meta,
        // A file the dataset's metadata names and that is not there: the dataset is damaged.
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => {
            return Err(DataError::Corrupt { path: path.to_path_buf(), message: "missing; the dataset's metadata names it".into() });
        }
        Err(error) => return Err(DataError::io(path)(error)),
    };
    let kind = meta.file_type();
    if kind.is_symlink() {
        return Err(DataError::Corrupt {
            path: path.to_path_buf(),
            message: "a symbolic link; a dataset's files are read only from its own directory (copy it with `cp -rL` to resolve links)".into(),
        });
    }
    if !kind.is_file() {
        return Err(DataError::Corrupt { path: path.to_path_buf(), message: "not a plain file (a directory, pipe or device)".into() });
    }
    Ok(meta)
}

/// Makes room to write `path` without following what is there: a file, link or pipe at that name
/// is removed (a link itself, never its target), so that the writer creates a new file. A
/// temporary name planted as a link to a file elsewhere can then not be written through.
pub fn clear_for_write(path: &Path) -> Result<(), DataError> {
    match std::fs::symlink_metadata(path) {
        Ok(meta) if meta.is_dir() => Err(DataError::Invalid(format!("cannot write {}: a directory is in the way", path.display()))),
        Ok(_) => std::fs::remove_file(path).map_err(DataError::io(path)),
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(error) => Err(DataError::io(path)(error)),
    }
}

/// Creates `path` as a new file ([`clear_for_write`] first; `create_new` so that nothing is
/// followed if a link appears in between).
pub fn create_fresh(path: &Path) -> Result<std::fs::File, DataError> {
    clear_for_write(path)?;
    std::fs::OpenOptions::new().write(true).create_new(true).open(path).map_err(DataError::io(path))
}

/// Reads `path`, refusing files larger than `limit` bytes (metadata files are small; a huge one
/// is not ours to load into memory) and anything but a plain file ([`check_plain_file`]).
pub(crate) fn read_limited(path: &Path, limit: u64) -> Result<Vec<u8>, DataError> {
    let meta = check_plain_file(path)?;
    if meta.len() > limit {
        return Err(DataError::Corrupt {
            path: path.to_path_buf(),
            message: format!("{} bytes, more than the {limit} a metadata file may have", meta.len()),
        });
    }
    std::fs::read(path).map_err(DataError::io(path))
}

/// Reads a file the user named (a config, a prompt, a task file): links are followed (it is the
/// user's own path), but it must be a regular file of at most `limit` bytes. `/dev/zero`, a pipe
/// or a directory is refused before it is opened, and a file that grows past `limit` while it is
/// read is refused too, so nothing reads without end or blocks.
pub fn read_regular_file(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    use std::io::{Error, ErrorKind, Read};
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(Error::new(ErrorKind::InvalidInput, "not a regular file (a directory, pipe or device)"));
    }
    let too_large = || Error::new(ErrorKind::InvalidInput, format!("larger than the {limit} bytes such a file may have"));
    if meta.len() > limit {
        return Err(too_large());
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    std::fs::File::open(path)?.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(too_large());
    }
    Ok(bytes)
}

/// [`read_regular_file`] as UTF-8 text.
pub fn read_regular_text(path: &Path, limit: u64) -> std::io::Result<String> {
    String::from_utf8(read_regular_file(path, limit)?).map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidData, "not UTF-8 text"))
}

/// Writes `bytes` to `path` atomically: a temporary file, fsync, rename, fsync the directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DataError> {
    let tmp = path.with_extension(format!("{}.tmp", path.extension().and_then(|e| e.to_str()).unwrap_or("")));
    {
        use std::io::Write;
        let mut file = create_fresh(&tmp)?;
        file.write_all(bytes).map_err(DataError::io(&tmp))?;
    }
    rename_synced(&tmp, path)
}
