//! Atomic file writes: every writer of the core (EXR, PNG, PLY) goes through
//! [`write_atomic`], so a file appears complete under its name or not at all, whoever else
//! is writing the same path at the same time.
//!
//! How: the content goes to a temporary file of its own in the target's folder (so the
//! rename stays on one file system and is atomic), named `.NAME.PID.N.tmp` with `N` from a
//! process-wide counter and created with `O_EXCL` (`create_new`, retried under the next `N`
//! if the name exists: a leftover of a crashed process that had the same pid), so no two
//! writers, threads or processes, ever share a temporary; it is written, `fsync`ed, renamed
//! over the target, and the folder is `fsync`ed (Linux), so the new name survives a crash.
//! On any error before the rename the temporary is removed. Its permissions are those of any
//! file created under the process's umask (`0o666 & !umask`), not a private temporary's 0600.
//! (The temporary name used to be `.NAME.PID.tmp`: two threads writing one path shared it,
//! and one's rename found it gone.)

use crate::error::{Error, Result};
use std::fs::{File, OpenOptions};
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Tries per write before giving up on finding a free temporary name: each existing name is
/// a leftover of a crash, so more than a handful in a row means something else is wrong.
const NAME_TRIES: u32 = 16;

static COUNTER: AtomicU64 = AtomicU64::new(0);

fn io_error(path: &Path, source: std::io::Error) -> Error {
    Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// A fresh temporary file beside `path`, created exclusively.
fn create_temp(path: &Path) -> Result<(PathBuf, File)> {
    let name = path
        .file_name()
        .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    let pid = std::process::id();
    let mut last = None;
    for _ in 0..NAME_TRIES {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let tmp = path.with_file_name(format!(".{name}.{pid}.{n}.tmp"));
        match OpenOptions::new().write(true).create_new(true).open(&tmp) {
            Ok(f) => return Ok((tmp, f)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last = Some(e),
            Err(e) => return Err(io_error(path, e)),
        }
    }
    Err(io_error(
        path,
        last.unwrap_or_else(|| std::io::Error::other("no free temporary name")),
    ))
}

/// Makes the folder entry of a renamed file durable (Linux; elsewhere nothing).
fn sync_folder(path: &Path) -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        File::open(dir)?.sync_all()?;
    }
    #[cfg(not(target_os = "linux"))]
    let _ = path;
    Ok(())
}

/// Writes `path` atomically: `write` puts the content into the (buffered) temporary file,
/// then it is flushed, `fsync`ed and renamed over `path` (see the module docs). An error of
/// `write`, or of any step, removes the temporary and leaves `path` as it was.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<File>) -> Result<()>,
) -> Result<()> {
    let (tmp, file) = create_temp(path)?;
    let mut w = BufWriter::new(file);
    let written = write(&mut w).and_then(|()| {
        let file = w.into_inner().map_err(|e| io_error(path, e.into_error()))?;
        file.sync_all().map_err(|e| io_error(path, e))?;
        drop(file);
        std::fs::rename(&tmp, path).map_err(|e| io_error(path, e))
    });
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    sync_folder(path).map_err(|e| io_error(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn folder(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("spheremap-atomic-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    /// One write's content: its writer and round, then 64 KiB of a byte derived from them,
    /// so a reader can tell one complete write from a mix or a cut.
    fn content(t: usize, k: usize) -> Vec<u8> {
        let mut v = format!("{t:02}:{k:02}\n").into_bytes();
        v.extend(std::iter::repeat_n((t * 31 + k) as u8, 64 << 10));
        v
    }

    fn is_one_write(b: &[u8]) -> bool {
        let Some(head) = b.get(..6).and_then(|h| std::str::from_utf8(h).ok()) else {
            return false;
        };
        let (Ok(t), Ok(k)) = (head[..2].parse::<usize>(), head[3..5].parse::<usize>()) else {
            return false;
        };
        b == content(t, k).as_slice()
    }

    #[test]
    fn eight_threads_writing_one_path_all_succeed_and_it_always_holds_one_whole_write() {
        let dir = folder("race");
        let path = dir.join("same.bin");
        let done = std::sync::atomic::AtomicBool::new(false);
        let reads = std::thread::scope(|s| {
            let reader = s.spawn(|| {
                let mut n = 0;
                while !done.load(Ordering::Relaxed) {
                    if let Ok(b) = std::fs::read(&path) {
                        assert!(is_one_write(&b), "a read saw a partial or mixed file");
                        n += 1;
                    }
                }
                n
            });
            let writers: Vec<_> = (0..8)
                .map(|t| {
                    let path = &path;
                    s.spawn(move || {
                        for k in 0..20 {
                            write_atomic(path, |w| {
                                w.write_all(&content(t, k)).map_err(|e| io_error(path, e))
                            })
                            .unwrap();
                        }
                    })
                })
                .collect();
            for w in writers {
                w.join().unwrap();
            }
            done.store(true, Ordering::Relaxed);
            reader.join().unwrap()
        });
        assert!(reads > 0);
        assert!(is_one_write(&std::fs::read(&path).unwrap()));
        assert_eq!(entries(&dir), ["same.bin"]);
        // The check can fail: a cut or mixed content is not one write.
        let mut cut = content(3, 4);
        assert!(is_one_write(&cut));
        cut.truncate(1000);
        assert!(!is_one_write(&cut));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failed_write_leaves_no_temporary_and_the_old_file_as_it_was() {
        let dir = folder("fail");
        let path = dir.join("kept.bin");
        write_atomic(&path, |w| {
            w.write_all(b"old").map_err(|e| io_error(&path, e))
        })
        .unwrap();
        let e = write_atomic(&path, |w| {
            w.write_all(&vec![7; 100_000]).unwrap();
            Err(Error::Invalid("the encoder gave up".into()))
        });
        assert!(matches!(e, Err(Error::Invalid(_))));
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(entries(&dir), ["kept.bin"]);
        // A folder that does not exist: an I/O error naming the target, nothing created.
        let nowhere = dir.join("missing").join("x.bin");
        let e = write_atomic(&nowhere, |_| Ok(())).unwrap_err();
        assert!(
            matches!(&e, Error::Io { path, .. } if path == &nowhere),
            "{e}"
        );
        assert_eq!(entries(&dir), ["kept.bin"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn the_file_has_the_permissions_of_a_normal_file_under_the_umask() {
        use std::os::unix::fs::PermissionsExt;
        let dir = folder("mode");
        let path = dir.join("a.bin");
        write_atomic(&path, |_| Ok(())).unwrap();
        let plain = dir.join("plain.bin");
        File::create(&plain).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&path), mode(&plain));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
