//! Output files that an operator's mistake or an interruption cannot spoil: an output that is
//! the input is refused, and a replay writes to a hidden partial file beside its output that is
//! renamed to the output's name only when the replay ends cleanly.

use std::fs::File;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use crate::error::DaemonError;

/// Refuse `output` when it is `input` (the same file, also through a symbolic or hard link).
pub fn refuse_same_file(input: &Path, output: &Path) -> Result<(), DaemonError> {
    let (Ok(i), Ok(o)) = (std::fs::metadata(input), std::fs::metadata(output)) else {
        // An output that does not exist yet cannot be the input.
        return Ok(());
    };
    if i.dev() == o.dev() && i.ino() == o.ino() {
        return Err(DaemonError::Argument {
            arg: "--out",
            reason: format!(
                "{} is the input log {} (the same file): the output must be another file",
                output.display(),
                input.display()
            ),
        });
    }
    Ok(())
}

/// A file written under a hidden partial name and renamed to its final name by
/// [`PartialOutput::commit`]; dropped without a commit, the partial file is removed. An output
/// that exists and is not a regular file (a device such as `/dev/null`, a FIFO) is written
/// directly: it is never replaced.
#[derive(Debug)]
pub struct PartialOutput {
    final_path: PathBuf,
    /// `None` when writing directly to a non-regular file.
    partial_path: Option<PathBuf>,
    file: Option<File>,
    committed: bool,
}

impl PartialOutput {
    /// Create the partial file beside `final_path` (`.NAME.partial-PID`, never an existing
    /// file). Nothing is written under `final_path` until the commit.
    pub fn create(final_path: &Path) -> Result<Self, DaemonError> {
        if final_path.is_dir() {
            return Err(DaemonError::CreateOutput {
                path: final_path.to_path_buf(),
                source: std::io::Error::other("it is a directory"),
            });
        }
        if std::fs::metadata(final_path).is_ok_and(|m| !m.is_file() && !m.is_dir()) {
            let file = File::options()
                .write(true)
                .open(final_path)
                .map_err(|source| DaemonError::CreateOutput {
                    path: final_path.to_path_buf(),
                    source,
                })?;
            return Ok(Self {
                final_path: final_path.to_path_buf(),
                partial_path: None,
                file: Some(file),
                committed: false,
            });
        }
        let name = final_path
            .file_name()
            .ok_or_else(|| DaemonError::Argument {
                arg: "--out",
                reason: format!("{} names no file", final_path.display()),
            })?
            .to_string_lossy();
        let partial_path =
            final_path.with_file_name(format!(".{name}.partial-{}", std::process::id()));
        let file = File::options()
            .write(true)
            .create_new(true)
            .open(&partial_path)
            .map_err(|source| DaemonError::CreateOutput {
                path: partial_path.clone(),
                source,
            })?;
        Ok(Self {
            final_path: final_path.to_path_buf(),
            partial_path: Some(partial_path),
            file: Some(file),
            committed: false,
        })
    }

    /// The partial file's path (`None` when writing directly to a non-regular file).
    pub fn partial_path(&self) -> Option<&Path> {
        self.partial_path.as_deref()
    }

    /// The file to write (once).
    pub fn take_file(&mut self) -> File {
        self.file.take().expect("the partial file is taken once")
    }

    /// Sync `file` (the one [`PartialOutput::take_file`] gave, written and flushed) and rename
    /// it to the final name.
    pub fn commit(mut self, file: File) -> Result<(), DaemonError> {
        let write_err = |source| DaemonError::WriteOutput {
            path: self.final_path.clone(),
            source,
        };
        self.committed = true;
        let Some(partial) = &self.partial_path else {
            return Ok(());
        };
        file.sync_all().map_err(write_err)?;
        drop(file);
        std::fs::rename(partial, &self.final_path).map_err(write_err)
    }
}

impl Drop for PartialOutput {
    fn drop(&mut self) {
        if let (false, Some(p)) = (self.committed, &self.partial_path) {
            let _ = std::fs::remove_file(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("gvf-out-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn the_input_is_never_the_output_also_through_links() {
        let d = temp_dir("same");
        let input = d.join("in.lcmlog");
        std::fs::write(&input, b"log").unwrap();
        assert!(refuse_same_file(&input, &input).is_err());
        std::os::unix::fs::symlink(&input, d.join("sym.lcmlog")).unwrap();
        assert!(refuse_same_file(&input, &d.join("sym.lcmlog")).is_err());
        std::fs::hard_link(&input, d.join("hard.lcmlog")).unwrap();
        assert!(refuse_same_file(&input, &d.join("hard.lcmlog")).is_err());
        assert!(refuse_same_file(&input, &d.join("./in.lcmlog")).is_err());
        assert!(refuse_same_file(&input, &d.join("new.lcmlog")).is_ok());
        std::fs::write(d.join("other.lcmlog"), b"log").unwrap();
        assert!(refuse_same_file(&input, &d.join("other.lcmlog")).is_ok());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn the_final_name_appears_only_at_the_commit() {
        use std::io::Write;
        let d = temp_dir("partial");
        let out = d.join("out.lcmlog");
        std::fs::write(&out, b"previous").unwrap();
        let mut p = PartialOutput::create(&out).unwrap();
        let mut f = p.take_file();
        f.write_all(b"new").unwrap();
        assert_eq!(std::fs::read(&out).unwrap(), b"previous");
        assert!(p.partial_path().unwrap().exists());
        p.commit(f).unwrap();
        assert_eq!(std::fs::read(&out).unwrap(), b"new");
        // Dropped without a commit (an error): the partial file goes, the output stays.
        let p = PartialOutput::create(&out).unwrap();
        let partial = p.partial_path().unwrap().to_path_buf();
        drop(p);
        assert!(!partial.exists());
        assert_eq!(std::fs::read(&out).unwrap(), b"new");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_device_is_written_directly_and_never_replaced() {
        use std::io::Write;
        let null = Path::new("/dev/null");
        let mut p = PartialOutput::create(null).unwrap();
        assert_eq!(p.partial_path(), None);
        let mut f = p.take_file();
        f.write_all(b"discarded").unwrap();
        p.commit(f).unwrap();
        let m = std::fs::metadata(null).unwrap();
        assert!(!m.is_file(), "/dev/null is still a device");
    }
}
