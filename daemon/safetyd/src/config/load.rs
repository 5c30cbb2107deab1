//! Reading a configuration file: parse, validate, resolve its relative paths and check that the
//! files it names exist. A path the file sets is relative to the file's directory; a built-in
//! default the file does not set (`models/...`) is relative to the data directory.

use std::path::{Path, PathBuf};

use super::data_dir::{data_dir, DataDir, DATA_DIR_ENV};
use super::error::{locate_key, ConfigError};
use super::{Config, Invalid};

/// The path keys (`section.key`) that must name an existing file once resolved.
const FILE_KEYS: [&str; 4] = [
    "models.front_card",
    "models.rear_card",
    "models.speed_card",
    "models.onnxruntime_library",
];

/// Every path key of `config` (`section.key`, the value).
fn path_fields(config: &mut Config) -> [(&'static str, &mut PathBuf); 5] {
    let (m, t) = (&mut config.models, &mut config.telemetry);
    [
        (FILE_KEYS[0], &mut m.front_card),
        (FILE_KEYS[1], &mut m.rear_card),
        (FILE_KEYS[2], &mut m.speed_card),
        (FILE_KEYS[3], &mut m.onnxruntime_library),
        ("telemetry.histogram_dir", &mut t.histogram_dir),
    ]
}

/// Does the TOML `table` give `field` (`section.key`, any nesting)?
fn table_sets(table: &toml::Table, field: &str) -> bool {
    let mut parts = field.split('.');
    let first = parts.next().and_then(|k| table.get(k));
    parts
        .try_fold(first, |v, k| v.map(|v| v.get(k)))
        .flatten()
        .is_some()
}

/// Resolve the relative paths of `config`: the keys for which `file_sets` is true against
/// `file_dir`, the others (built-in defaults) against `data`. Returns the keys resolved against
/// `data`.
fn resolve_paths(
    config: &mut Config,
    file_sets: impl Fn(&str) -> bool,
    file_dir: &Path,
    data: &Path,
) -> Vec<&'static str> {
    let mut defaulted = Vec::new();
    for (field, p) in path_fields(config) {
        if p.as_os_str().is_empty() || p.is_absolute() {
            continue;
        }
        let base = if file_sets(field) {
            file_dir
        } else {
            defaulted.push(field);
            data
        };
        *p = base.join(&*p);
    }
    defaulted
}

/// Checks that configured files exist (after resolution); a missing built-in default says
/// where it was looked for.
fn check_paths(config: &Config, defaulted: &[&str], data: &DataDir) -> Result<(), Invalid> {
    let m = &config.models;
    let files = [
        &m.front_card,
        &m.rear_card,
        &m.speed_card,
        &m.onnxruntime_library,
    ];
    for (field, p) in FILE_KEYS.into_iter().zip(files) {
        if p.as_os_str().is_empty() || p.is_file() {
            continue;
        }
        let mut reason = format!("{} does not exist", p.display());
        if defaulted.contains(&field) {
            reason.push_str(&format!(
                " (the built-in default, not set in the file, resolved against the data directory {} found as {}; set `{field}` or {DATA_DIR_ENV})",
                data.path.display(),
                data.source
            ));
        }
        return Invalid::field(field, reason);
    }
    Ok(())
}

/// The built-in defaults with their paths resolved as [`load`]`(None)` resolves them (no
/// checks), and the data directory used.
pub fn resolved_defaults() -> (Config, DataDir) {
    let data = data_dir();
    let mut config = Config::default();
    resolve_paths(&mut config, |_| false, &data.path, &data.path);
    (config, data)
}

/// What `gvf-safetyd print-config` prints: the built-in defaults as TOML, with the model
/// cards as they resolve now, so that a saved copy works from any directory.
pub fn print_config() -> String {
    let (config, data) = resolved_defaults();
    format!(
        "# gvf-safetyd print-config: the full built-in configuration, the model cards resolved\n\
         # against the data directory ({}):\n# {}\n{}",
        data.source,
        data.path.display(),
        config.to_toml()
    )
}

/// Load `path` (or the built-in defaults when `None`), validate, resolve relative paths, and
/// check that the configured files exist.
pub fn load(path: Option<&Path>) -> Result<Config, ConfigError> {
    let data = data_dir();
    let (mut config, table, file_dir, text, file) = match path {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| ConfigError::Read {
                file: p.to_path_buf(),
                source: e,
            })?;
            let config = Config::from_toml(&text, p)?;
            // Which keys the file gives (the values come from the serde pass above).
            let table: toml::Table = text.parse().map_err(|e| ConfigError::parse(p, &text, &e))?;
            let dir = p.parent().map(Path::to_path_buf).unwrap_or_default();
            let dir = if dir.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                dir
            };
            (config, table, dir, Some(text), p.to_path_buf())
        }
        None => (
            Config::default(),
            toml::Table::new(),
            data.path.clone(),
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
    let defaulted = resolve_paths(
        &mut config,
        |field| table_sets(&table, field),
        &file_dir,
        &data.path,
    );
    check_paths(&config, &defaulted, &data).map_err(invalid)?;
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> toml::Table {
        text.parse().unwrap()
    }

    #[test]
    fn key_presence_in_every_toml_spelling() {
        for text in [
            "[models]\nfront_card = \"a\"\n",
            "models.front_card = \"a\"\n",
            "models = { front_card = \"a\" }\n",
        ] {
            let t = table(text);
            assert!(table_sets(&t, "models.front_card"), "{text}");
            assert!(!table_sets(&t, "models.rear_card"), "{text}");
            assert!(!table_sets(&t, "telemetry.histogram_dir"), "{text}");
        }
        assert!(!table_sets(
            &table("[controller]\nbeta1 = 0.4\n"),
            "models.front_card"
        ));
    }

    #[test]
    fn set_keys_resolve_against_the_file_and_defaults_against_the_data_dir() {
        let text =
            "[models]\nrear_card = \"mine/rear.card.json\"\n[telemetry]\nhistogram_dir = \"h\"\n";
        let mut c = Config::from_toml(text, Path::new("c.toml")).unwrap();
        let t = table(text);
        let defaulted = resolve_paths(
            &mut c,
            |f| table_sets(&t, f),
            Path::new("/etc/gvf"),
            Path::new("/usr/share/gvf-safety"),
        );
        assert_eq!(defaulted, ["models.front_card", "models.speed_card"]);
        let m = &c.models;
        assert_eq!(
            m.front_card,
            Path::new("/usr/share/gvf-safety/models/front_safety.card.json")
        );
        assert_eq!(m.rear_card, Path::new("/etc/gvf/mine/rear.card.json"));
        assert_eq!(
            m.speed_card,
            Path::new("/usr/share/gvf-safety/models/speed.card.json")
        );
        assert_eq!(m.onnxruntime_library, PathBuf::new());
        assert_eq!(c.telemetry.histogram_dir, Path::new("/etc/gvf/h"));
    }

    #[test]
    fn a_short_override_elsewhere_uses_the_data_dir_models() {
        let dir = std::env::temp_dir().join(format!("gvf-cfg-elsewhere-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("override.toml");
        std::fs::write(&p, "[controller]\nbeta1 = 0.4\n").unwrap();
        let c = load(Some(&p)).unwrap();
        assert_eq!(c.controller.beta1, 0.4);
        let data = data_dir().path;
        assert_eq!(
            c.models.front_card,
            data.join("models/front_safety.card.json")
        );
        assert!(c.models.front_card.is_file());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn print_config_is_the_defaults_with_resolved_model_cards() {
        let text = print_config();
        assert!(text.starts_with("# gvf-safetyd print-config"), "{text}");
        let c = Config::from_toml(&text, Path::new("print-config")).unwrap();
        let (resolved, data) = resolved_defaults();
        assert_eq!(c, resolved);
        assert!(c.models.front_card.starts_with(&data.path));
        let mut back = c.clone();
        back.models = Config::default().models;
        assert_eq!(back, Config::default());
    }

    #[test]
    fn every_example_config_loads_and_validates() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/examples");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        assert!(files.len() >= 3, "{files:?}");
        for f in &files {
            let c = load(Some(f)).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            c.validate().unwrap();
            assert!(c.models.front_card.is_file(), "{}", f.display());
        }
    }
}
