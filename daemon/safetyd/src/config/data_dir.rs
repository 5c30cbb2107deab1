//! The data directory: where the built-in default paths (`models/*.card.json`) are found when a
//! config file does not set them.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// The environment variable naming the data directory (it holds `models/`).
pub const DATA_DIR_ENV: &str = "GVF_SAFETY_DATA_DIR";

/// Which rule found the data directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataDirSource {
    /// `GVF_SAFETY_DATA_DIR`.
    Env,
    /// `<exe>/../share/gvf-safety` of an installed binary.
    Install,
    /// A directory with `models/` and `Cargo.toml`, upward from the current directory, then
    /// from the executable.
    SourceTree,
    /// None of the above: the current directory.
    CurrentDir,
}

impl std::fmt::Display for DataDirSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DataDirSource::Env => DATA_DIR_ENV,
            DataDirSource::Install => "the install's share directory beside the executable",
            DataDirSource::SourceTree => "the source tree",
            DataDirSource::CurrentDir => "the current directory (no data directory found)",
        })
    }
}

/// The data directory and the rule that found it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DataDir {
    /// The directory (absolute when the current directory is known).
    pub path: PathBuf,
    /// Which rule found it.
    pub source: DataDirSource,
}

/// The data directory of this process. In order: `GVF_SAFETY_DATA_DIR`, the install's share
/// directory beside the executable (`<exe>/../share/gvf-safety`), then the source tree.
pub fn data_dir() -> DataDir {
    find_data_dir(
        std::env::var_os(DATA_DIR_ENV),
        std::env::current_exe().ok().as_deref(),
        std::env::current_dir().ok().as_deref(),
    )
}

/// [`data_dir`] for a given environment value, executable and current directory. An empty
/// `GVF_SAFETY_DATA_DIR` counts as unset; a set one is used whether it exists or not (a missing
/// file is then reported under it).
fn find_data_dir(env: Option<OsString>, exe: Option<&Path>, cwd: Option<&Path>) -> DataDir {
    let cwd_or_dot = || cwd.map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    if let Some(dir) = env.filter(|v| !v.is_empty()) {
        return DataDir {
            path: cwd_or_dot().join(dir),
            source: DataDirSource::Env,
        };
    }
    let exe_dir = exe.and_then(Path::parent);
    if let Some(share) = exe_dir
        .and_then(Path::parent)
        .map(|prefix| prefix.join("share").join("gvf-safety"))
        .filter(|share| share.is_dir())
    {
        return DataDir {
            path: share,
            source: DataDirSource::Install,
        };
    }
    match source_tree(&[cwd, exe_dir]) {
        Some(path) => DataDir {
            path,
            source: DataDirSource::SourceTree,
        },
        None => DataDir {
            path: cwd_or_dot(),
            source: DataDirSource::CurrentDir,
        },
    }
}

/// The first directory holding `models/` and `Cargo.toml`, upward from each start in turn.
fn source_tree(starts: &[Option<&Path>]) -> Option<PathBuf> {
    starts
        .iter()
        .flatten()
        .flat_map(|start| start.ancestors())
        .find(|dir| dir.join("models").is_dir() && dir.join("Cargo.toml").is_file())
        .map(Path::to_path_buf)
}

/// The project's source tree, for the tools that work on it (benchmarks): the first directory
/// with `models/` and `Cargo.toml` upward from the current directory, then from the
/// executable; else the current directory.
pub fn project_root() -> PathBuf {
    let cwd = std::env::current_dir().ok();
    let exe = std::env::current_exe().ok();
    source_tree(&[cwd.as_deref(), exe.as_deref().and_then(Path::parent)])
        .or(cwd)
        .unwrap_or_else(|| PathBuf::from("."))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory under the system temp dir, removed by the caller.
    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("gvf-datadir-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn env_then_install_share_then_source_tree_then_cwd() {
        let d = scratch("order");
        let prefix = d.join("prefix");
        let exe = prefix.join("bin/gvf-safetyd");
        let tree = d.join("src");
        std::fs::create_dir_all(tree.join("models")).unwrap();
        std::fs::write(tree.join("Cargo.toml"), "").unwrap();
        let elsewhere = d.join("elsewhere");
        std::fs::create_dir_all(&elsewhere).unwrap();
        let in_tree = tree.join("config");

        // Neither a share directory nor a source tree above the executable or the cwd.
        let got = find_data_dir(None, Some(&exe), Some(&elsewhere));
        assert_eq!(got.source, DataDirSource::CurrentDir);
        assert_eq!(got.path, elsewhere);
        // The source tree, upward from the current directory.
        let got = find_data_dir(None, Some(&exe), Some(&in_tree));
        assert_eq!(
            (got.source, got.path),
            (DataDirSource::SourceTree, tree.clone())
        );
        // The source tree, upward from the executable.
        let tree_exe = tree.join("target/release/gvf-safetyd");
        let got = find_data_dir(None, Some(&tree_exe), Some(&elsewhere));
        assert_eq!(
            (got.source, got.path),
            (DataDirSource::SourceTree, tree.clone())
        );
        // An installed share directory wins over the source tree.
        std::fs::create_dir_all(prefix.join("share/gvf-safety")).unwrap();
        let got = find_data_dir(None, Some(&exe), Some(&in_tree));
        assert_eq!(got.source, DataDirSource::Install);
        assert_eq!(got.path, prefix.join("share/gvf-safety"));
        // The environment wins over everything; relative to the current directory; empty = unset.
        let got = find_data_dir(Some("data".into()), Some(&exe), Some(&elsewhere));
        assert_eq!(
            (got.source, got.path),
            (DataDirSource::Env, elsewhere.join("data"))
        );
        let got = find_data_dir(Some("".into()), Some(&exe), Some(&elsewhere));
        assert_eq!(got.source, DataDirSource::Install);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
