//! Reading a configuration file: parse, validate, resolve its relative paths and check that the
//! files it names exist; without a file, the built-in defaults on the project root.

use std::path::{Path, PathBuf};

use super::error::{locate_key, ConfigError};
use super::{Config, Invalid};

/// Make the relative paths of `config` relative to `base`.
fn resolve_paths(config: &mut Config, base: &Path) {
    let fix = |p: &mut PathBuf| {
        if !p.as_os_str().is_empty() && p.is_relative() {
            *p = base.join(&*p);
        }
    };
    fix(&mut config.models.front_card);
    fix(&mut config.models.rear_card);
    fix(&mut config.models.speed_card);
    fix(&mut config.models.onnxruntime_library);
    fix(&mut config.telemetry.histogram_dir);
}

/// Checks that configured files exist (after resolution).
fn check_paths(config: &Config) -> Result<(), Invalid> {
    let m = &config.models;
    let files = [
        ("models.front_card", &m.front_card),
        ("models.rear_card", &m.rear_card),
        ("models.speed_card", &m.speed_card),
        ("models.onnxruntime_library", &m.onnxruntime_library),
    ];
    for (field, p) in files {
        if !p.as_os_str().is_empty() && !p.is_file() {
            return Invalid::field(field, format!("{} does not exist", p.display()));
        }
    }
    Ok(())
}

/// The project root for the built-in defaults: `GVF_SAFETY_ROOT` if set, else the first
/// directory containing `models/` found upward from the current directory, then from the
/// executable; else the current directory.
pub fn project_root() -> PathBuf {
    if let Some(root) = std::env::var_os("GVF_SAFETY_ROOT") {
        return PathBuf::from(root);
    }
    let starts = [
        std::env::current_dir().ok(),
        std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(Path::to_path_buf)),
    ];
    for start in starts.into_iter().flatten() {
        for dir in start.ancestors() {
            if dir.join("models").is_dir() && dir.join("Cargo.toml").is_file() {
                return dir.to_path_buf();
            }
        }
    }
    std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."))
}

/// Load `path` (or the built-in defaults when `None`), validate, resolve relative paths, and
/// check that the configured files exist.
pub fn load(path: Option<&Path>) -> Result<Config, ConfigError> {
    let (mut config, base, text, file) = match path {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| ConfigError::Read {
                file: p.to_path_buf(),
                source: e,
            })?;
            let config = Config::from_toml(&text, p)?;
            let dir = p.parent().map(Path::to_path_buf).unwrap_or_default();
            let dir = if dir.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                dir
            };
            (config, dir, Some(text), p.to_path_buf())
        }
        None => (
            Config::default(),
            project_root(),
            None,
            PathBuf::from("<built-in defaults>"),
        ),
    };
    let invalid = |Invalid { field, reason }: Invalid| {
        let line = text.as_deref().and_then(|t| locate_key(t, &field));
        ConfigError::Invalid {
            file: file.clone(),
            line,
            field,
            reason,
        }
    };
    config.validate().map_err(invalid)?;
    resolve_paths(&mut config, &base);
    check_paths(&config).map_err(invalid)?;
    Ok(config)
}
