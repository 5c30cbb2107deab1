//! Finding and loading the ONNX Runtime shared library (`ort` is built with `load-dynamic`).

use std::path::{Path, PathBuf};

/// Where the library was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OrtSource {
    /// `models.onnxruntime_library` in the config.
    Config,
    /// The `ORT_DYLIB_PATH` environment variable.
    Env,
    /// The project's `.venv` (pip `onnxruntime`).
    Venv,
    /// The system loader path.
    System,
}

/// The library to load and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OrtLibrary {
    /// Path (or bare file name for the system loader).
    pub path: PathBuf,
    /// Which rule found it.
    pub source: OrtSource,
}

/// The library could not be found or loaded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OrtLibError {
    /// A configured or `ORT_DYLIB_PATH` path does not exist.
    #[error("ONNX Runtime library {} (from {origin}) does not exist; {HOW_TO_INSTALL}", path.display())]
    Missing {
        /// The path given.
        path: PathBuf,
        /// `config` or `ORT_DYLIB_PATH`.
        origin: &'static str,
    },
    /// Nothing found anywhere.
    #[error("no ONNX Runtime library found (config `models.onnxruntime_library`, ORT_DYLIB_PATH, the project's .venv, the system loader path); {HOW_TO_INSTALL}")]
    NotFound,
    /// Found but not loadable (wrong file, wrong version).
    #[error("cannot load ONNX Runtime library {}: {reason}; {HOW_TO_INSTALL}", path.display())]
    Load {
        /// The library path.
        path: PathBuf,
        /// ort's message.
        reason: String,
    },
}

/// Installation hint in every error.
pub const HOW_TO_INSTALL: &str = "install it with `scripts/setup.sh` (creates .venv with pip onnxruntime==1.31.1) or set ORT_DYLIB_PATH to libonnxruntime.so (>= 1.31)";

/// `.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so*` under `root`.
fn venv_library(root: &Path) -> Option<PathBuf> {
    let lib = root.join(".venv").join("lib");
    let mut pythons: Vec<PathBuf> = std::fs::read_dir(&lib)
        .ok()?
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with("python3"))
        .map(|e| e.path())
        .collect();
    pythons.sort();
    for py in pythons.iter().rev() {
        let capi = py.join("site-packages/onnxruntime/capi");
        let Ok(entries) = std::fs::read_dir(&capi) else {
            continue;
        };
        let mut libs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok())
            .filter(|e| {
                e.file_name()
                    .to_string_lossy()
                    .starts_with("libonnxruntime.so")
            })
            .map(|e| e.path())
            .collect();
        libs.sort();
        if let Some(l) = libs.pop() {
            return Some(l);
        }
    }
    None
}

/// Search upward from each start directory for a `.venv` holding the library.
pub fn find_in_venv(starts: &[PathBuf]) -> Option<PathBuf> {
    for start in starts {
        for dir in start.ancestors() {
            if let Some(l) = venv_library(dir) {
                return Some(l);
            }
        }
    }
    None
}

/// Is `libonnxruntime.so` on the system loader path (LD_LIBRARY_PATH or the usual dirs)?
fn system_library() -> Option<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::env::var_os("LD_LIBRARY_PATH")
        .map(|v| std::env::split_paths(&v).collect())
        .unwrap_or_default();
    for d in [
        "/usr/local/lib",
        "/usr/lib",
        "/usr/lib/x86_64-linux-gnu",
        "/usr/lib/aarch64-linux-gnu",
        "/lib",
    ] {
        dirs.push(PathBuf::from(d));
    }
    dirs.into_iter()
        .map(|d| d.join("libonnxruntime.so"))
        .find(|p| p.exists())
}

/// Find the ONNX Runtime library. Order: `configured` (the config key; empty = not set), then
/// `ORT_DYLIB_PATH`, then the project's own `.venv` (searched upward from the executable's
/// directory, never from the current directory, for
/// `.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so*`), then the system loader
/// path (`libonnxruntime.so`). Nothing named by a bus message is ever loaded.
pub fn find_onnxruntime_library(configured: Option<&Path>) -> Result<OrtLibrary, OrtLibError> {
    if let Some(p) = configured.filter(|p| !p.as_os_str().is_empty()) {
        return if p.is_file() {
            Ok(OrtLibrary {
                path: p.to_path_buf(),
                source: OrtSource::Config,
            })
        } else {
            Err(OrtLibError::Missing {
                path: p.to_path_buf(),
                origin: "config models.onnxruntime_library",
            })
        };
    }
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|v| !v.is_empty()) {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(OrtLibrary {
                path: p,
                source: OrtSource::Env,
            })
        } else {
            Err(OrtLibError::Missing {
                path: p,
                origin: "ORT_DYLIB_PATH",
            })
        };
    }
    // From the executable only, never from the current directory: a `.venv` planted in a
    // writable directory above wherever the daemon was started must not be loaded as code.
    let starts: Vec<PathBuf> = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
        .into_iter()
        .collect();
    if let Some(p) = find_in_venv(&starts) {
        return Ok(OrtLibrary {
            path: p,
            source: OrtSource::Venv,
        });
    }
    if let Some(p) = system_library() {
        return Ok(OrtLibrary {
            path: p,
            source: OrtSource::System,
        });
    }
    Err(OrtLibError::NotFound)
}

/// The process's one ONNX Runtime environment (ONNX Runtime allows only one per process).
static ENVIRONMENT: std::sync::OnceLock<(ort::environment::Environment, OrtLibrary)> =
    std::sync::OnceLock::new();

/// Find and load the library, and create the ONNX Runtime environment. Both happen once per
/// process; later calls return the same environment and library (and still fail if a
/// configured path does not exist).
pub fn init_onnxruntime(
    configured: Option<&Path>,
) -> Result<(ort::environment::Environment, OrtLibrary), OrtLibError> {
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let lib = find_onnxruntime_library(configured)?;
    let _guard = INIT.lock().unwrap_or_else(|p| p.into_inner());
    if let Some((env, first)) = ENVIRONMENT.get() {
        return Ok((env.clone(), first.clone()));
    }
    let load_err = |reason: String| OrtLibError::Load {
        path: lib.path.clone(),
        reason,
    };
    let builder = ort::init_from(&lib.path).map_err(|e| load_err(e.to_string()))?;
    let env = builder
        .with_name("gvf-safetyd")
        .build()
        .map_err(|e| load_err(e.to_string()))?;
    let _ = ENVIRONMENT.set((env.clone(), lib.clone()));
    Ok((env, lib))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configured_path_must_exist() {
        let e = find_onnxruntime_library(Some(Path::new("/nonexistent/libonnxruntime.so")))
            .unwrap_err();
        assert!(matches!(e, OrtLibError::Missing { .. }));
        assert!(e.to_string().contains("scripts/setup.sh"));
    }

    #[test]
    fn venv_search_walks_upward() {
        let root = std::env::temp_dir().join(format!("gvf-venv-{}", std::process::id()));
        let capi = root.join(".venv/lib/python3.11/site-packages/onnxruntime/capi");
        std::fs::create_dir_all(&capi).unwrap();
        std::fs::write(capi.join("libonnxruntime.so.1.31.1"), b"").unwrap();
        let deep = root.join("a/b/c");
        std::fs::create_dir_all(&deep).unwrap();
        let found = find_in_venv(&[deep]).unwrap();
        assert!(
            found.ends_with("capi/libonnxruntime.so.1.31.1"),
            "{found:?}"
        );
        std::fs::remove_dir_all(&root).unwrap();
        assert_eq!(find_in_venv(&[PathBuf::from("/proc/self")]), None);
    }
}
