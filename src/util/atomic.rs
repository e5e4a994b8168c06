//! Write-to-temporary-then-rename, so a crash or a bad input never leaves a half-written file.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// A file being written next to its final path; it appears under that path only on
/// [`AtomicFile::commit`]. Dropping it without committing removes the temporary.
pub struct AtomicFile {
    target: PathBuf,
    temp: tempfile::NamedTempFile,
}

impl AtomicFile {
    pub fn create(target: impl AsRef<Path>) -> io::Result<Self> {
        let target = target.as_ref().to_path_buf();
        let dir = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let name = target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let prefix = format!(".{name}.");
        let mut builder = tempfile::Builder::new();
        builder.prefix(&prefix).suffix(".tmp");
        // Temporaries are private (0600) by default; the committed file should have the mode any
        // new file gets (0666 less the umask), or other users and tools could not read our caches.
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            builder.permissions(std::fs::Permissions::from_mode(0o666));
        }
        let temp = builder.tempfile_in(dir)?;
        Ok(Self { target, temp })
    }

    /// The open temporary file.
    pub fn file(&mut self) -> &mut File {
        self.temp.as_file_mut()
    }

    /// Where the temporary is, for writers that open files by path (the OpenVDB bridge).
    pub fn path(&self) -> &Path {
        self.temp.path()
    }

    /// Flushes, syncs and renames the temporary onto the target path, then syncs the folder so
    /// the rename itself survives a power cut (a crash then leaves the old file or the new one).
    pub fn commit(self) -> io::Result<()> {
        self.temp.as_file().sync_all()?;
        self.temp.persist(&self.target).map_err(|e| e.error)?;
        if let Some(dir) = self.target.parent().filter(|p| !p.as_os_str().is_empty()) {
            // Some file systems cannot sync a folder (EINVAL); the rename has happened anyway.
            if let Ok(d) = File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    }
}

/// Runs `write` against a buffered temporary next to `target` and renames it into place only
/// when `write` succeeds.
pub fn write_atomically<E: From<io::Error>>(
    target: impl AsRef<Path>,
    write: impl FnOnce(&mut BufWriter<&mut File>) -> Result<(), E>,
) -> Result<(), E> {
    let mut file = AtomicFile::create(target)?;
    {
        let mut buffered = BufWriter::with_capacity(1 << 20, file.file());
        write(&mut buffered)?;
        buffered.flush()?;
    }
    file.commit()?;
    Ok(())
}

/// Whether `name` is a temporary a killed writer leaves: [`AtomicFile`]'s `.{name}.{random}.tmp`
/// or the USD bridge's `.{name}.{pid}.tmp.usdc`.
fn is_temporary_file(name: &str) -> bool {
    name.starts_with('.') && (name.ends_with(".tmp") || name.ends_with(".tmp.usdc"))
}

/// Removes the temporaries [`AtomicFile`] leaves behind when its process is killed (SIGKILL runs
/// no destructor): files named `.{name}.{random}.tmp` anywhere below `dir`, and the USD writer's
/// `.usd-staging.*` folders. Returns how many. Only the folder's one writer (it holds the
/// [`crate::util::lock`]) may call this: another writer's temporaries look the same.
pub fn remove_stale_temporaries(dir: &Path) -> io::Result<usize> {
    let mut removed = 0;
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e),
    };
    for entry in entries {
        let entry = entry?;
        let path = entry.path();
        let kind = entry.file_type()?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if kind.is_dir() && name.starts_with(".usd-staging.") {
            std::fs::remove_dir_all(&path)?;
            removed += 1;
        } else if kind.is_dir() {
            removed += remove_stale_temporaries(&path)?;
        } else if kind.is_file() && is_temporary_file(&name) {
            std::fs::remove_file(&path)?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Writes a whole byte buffer atomically.
pub fn write_bytes_atomically(target: impl AsRef<Path>, bytes: &[u8]) -> io::Result<()> {
    write_atomically(target, |w| w.write_all(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.bin");
        let result: Result<(), io::Error> = write_atomically(&target, |w| {
            w.write_all(b"partial")?;
            Err(io::Error::other("bad input"))
        });
        assert!(result.is_err());
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn stale_temporaries_of_a_killed_writer_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("ply")).unwrap();
        let stale = dir.path().join("ply/.frame_0003.ply.gZeyrG.tmp");
        std::fs::write(&stale, b"half").unwrap();
        std::fs::write(dir.path().join("ply/frame_0002.ply"), b"whole").unwrap();
        assert_eq!(remove_stale_temporaries(dir.path()).unwrap(), 1);
        assert!(!stale.exists());
        assert!(dir.path().join("ply/frame_0002.ply").exists());
    }

    #[test]
    fn committed_write_appears_whole() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.bin");
        write_bytes_atomically(&target, b"hello").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"hello");
    }

    /// The committed file has an ordinary file's mode (as `File::create` would give it under the
    /// same umask), not the temporary's private 0600.
    #[cfg(unix)]
    #[test]
    fn committed_file_has_the_mode_of_a_new_file() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let ours = dir.path().join("ours.bin");
        write_bytes_atomically(&ours, b"x").unwrap();
        let plain = dir.path().join("plain.bin");
        std::fs::write(&plain, b"x").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&ours), mode(&plain));
    }
}
