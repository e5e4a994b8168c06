//! One writer per output folder: an OS advisory lock (`flock`) on a file under `OUT/.splatbake/`,
//! held for the whole run, with the holder's PID, host and start time written in it so a refusal
//! can say who holds it. The kernel drops a `flock` when its process dies (SIGKILL included), so a
//! lock file whose lock nobody holds is stale and is simply taken over.
//!
//! Locks are advisory and local: two processes on one machine exclude each other; on network file
//! systems `flock` may not reach other hosts (NFSv4 maps it to byte-range locks, older NFS does
//! not), which is why the holder's host is written in the file.

use std::fs::File;
use std::io::{self, Read, Seek, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

/// The folder under an output folder where the locks live (the bake's state folder).
pub const LOCK_DIR: &str = ".splatbake";

#[derive(Debug, Error)]
pub enum LockError {
    #[error(
        "{folder}: another splatbake is writing this folder ({holder}; lock {lock}); wait for it to finish, \
         stop it, or choose another output folder"
    )]
    Busy { folder: PathBuf, lock: PathBuf, holder: String },
    #[error("{folder}: cannot write the output folder ({source}); choose a writable folder")]
    NotWritable {
        folder: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{lock}: {source}")]
    Io {
        lock: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// A held lock; released (and its file removed) when dropped.
#[derive(Debug)]
pub struct FolderLock {
    path: PathBuf,
    file: File,
    /// Who held a stale lock this one took over, for a note in the run's report.
    pub took_over: Option<String>,
}

/// Takes the lock `OUT/.splatbake/{name}` without waiting: refused with [`LockError::Busy`]
/// naming the lock file and its holder while another live process holds it.
pub fn lock_folder(out: &Path, name: &str) -> Result<FolderLock, LockError> {
    let dir = out.join(LOCK_DIR);
    let not_writable = |source| LockError::NotWritable { folder: out.to_path_buf(), source };
    std::fs::create_dir_all(&dir).map_err(not_writable)?;
    let path = dir.join(name);
    let io = |source| LockError::Io { lock: path.clone(), source };
    // The holder removes the file when it is done; one opened just before that removal is locked
    // but no longer the file at `path`, so try again with the new one.
    for _ in 0..16 {
        let mut file = match std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path)
        {
            Ok(f) => f,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                std::fs::create_dir_all(&dir).map_err(not_writable)?;
                continue;
            }
            Err(e) if matches!(e.kind(), io::ErrorKind::PermissionDenied | io::ErrorKind::ReadOnlyFilesystem) => {
                return Err(not_writable(e))
            }
            Err(e) => return Err(io(e)),
        };
        if !try_flock(&file).map_err(io)? {
            let holder = read_holder(&mut file).unwrap_or_else(|| "holder unknown".into());
            return Err(LockError::Busy { folder: out.to_path_buf(), lock: path, holder });
        }
        if !same_file(&file, &path) {
            continue;
        }
        let stale = read_holder(&mut file);
        write_holder(&mut file).map_err(io)?;
        if let Some(who) = &stale {
            log::warn!("{}: took over a stale lock ({who}: that process is gone)", path.display());
        }
        return Ok(FolderLock { path, file, took_over: stale });
    }
    Err(io(io::Error::other("the lock file kept being replaced while taking it")))
}

impl FolderLock {
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for FolderLock {
    /// Removes the file while still holding the lock (a process that opened it meanwhile sees the
    /// path changed and retries), then closes it, which releases the lock; the empty lock folder
    /// goes too.
    fn drop(&mut self) {
        if same_file(&self.file, &self.path) {
            let _ = std::fs::remove_file(&self.path);
        }
        if let Some(dir) = self.path.parent() {
            let _ = std::fs::remove_dir(dir);
        }
    }
}

/// `flock(LOCK_EX | LOCK_NB)`: true when taken, false when another open file holds it.
fn try_flock(file: &File) -> io::Result<bool> {
    use std::os::fd::AsRawFd;
    loop {
        // SAFETY: flock on a file descriptor this process owns for the call's duration.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc == 0 {
            return Ok(true);
        }
        let e = io::Error::last_os_error();
        match e.raw_os_error() {
            Some(libc::EWOULDBLOCK) => return Ok(false),
            Some(libc::EINTR) => continue,
            _ => return Err(e),
        }
    }
}

/// Whether `file` is still the file at `path` (same device and inode).
fn same_file(file: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// The holder line written in a lock file, if it has one.
fn read_holder(file: &mut File) -> Option<String> {
    let mut text = String::new();
    file.rewind().ok()?;
    file.read_to_string(&mut text).ok()?;
    let text = text.trim();
    (!text.is_empty()).then(|| text.lines().collect::<Vec<_>>().join(", "))
}

fn write_holder(file: &mut File) -> io::Result<()> {
    let started = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let text = format!("pid {}\nhost {}\nstarted {started} (unix time)\n", std::process::id(), hostname());
    file.set_len(0)?;
    file.rewind()?;
    file.write_all(text.as_bytes())?;
    file.sync_all()
}

/// This machine's name (`gethostname`), or `unknown host`.
pub fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname NUL-terminates within it or fails.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return "unknown host".into();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_is_refused_naming_the_holder_and_freed_on_drop() {
        let dir = tempfile::tempdir().unwrap();
        let first = lock_folder(dir.path(), "lock").unwrap();
        assert!(first.took_over.is_none());
        let e = lock_folder(dir.path(), "lock").unwrap_err().to_string();
        assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
        assert!(e.contains(".splatbake/lock"), "{e}");
        // Another name is another lock (batch shards).
        let other = lock_folder(dir.path(), "batch.1-of-2.lock").unwrap();
        drop(other);
        drop(first);
        assert!(!dir.path().join(LOCK_DIR).exists());
        drop(lock_folder(dir.path(), "lock").unwrap());
    }

    #[test]
    fn a_lock_file_nobody_holds_is_stale_and_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join(LOCK_DIR)).unwrap();
        std::fs::write(dir.path().join(LOCK_DIR).join("lock"), "pid 4242\nhost gone\n").unwrap();
        let lock = lock_folder(dir.path(), "lock").unwrap();
        assert_eq!(lock.took_over.as_deref(), Some("pid 4242, host gone"));
        let text = std::fs::read_to_string(lock.path()).unwrap();
        assert!(text.starts_with(&format!("pid {}\n", std::process::id())), "{text}");
    }
}
