//! Configuration errors that name the file, the line and the field, and the small locator that
//! finds the line of a `section.key` in a TOML text for semantic (post-parse) errors.

use std::path::{Path, PathBuf};

/// Why a configuration could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{}: cannot read config", file.display())]
    Read {
        /// The config file.
        file: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// TOML syntax, an unknown key or a wrong type.
    #[error("{}:{line}:{column}: {message}", file.display())]
    Parse {
        /// The config file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// toml's message (names the key).
        message: String,
    },
    /// A value out of range, inconsistent values, or a missing file.
    #[error("{}{}: field `{field}`: {reason}", file.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Invalid {
        /// The config file (or `<built-in defaults>`).
        file: PathBuf,
        /// 1-based line of the key, when the file gives it.
        line: Option<usize>,
        /// `section.key`.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

/// 1-based (line, column) of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text.as_bytes()[..offset];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let col = offset
        - before
            .iter()
            .rposition(|&b| b == b'\n')
            .map_or(0, |p| p + 1)
        + 1;
    (line, col)
}

impl ConfigError {
    /// From a toml error, with the position taken from its span.
    pub fn parse(file: &Path, text: &str, e: &toml::de::Error) -> Self {
        let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
        let mut message = e.message().trim().to_string();
        // Type errors point at the value: name the key of that line too.
        if let Some((key, _)) = text.lines().nth(line - 1).and_then(|l| l.split_once('=')) {
            let key = key.trim().trim_matches('"');
            if !key.is_empty() && !message.contains(key) {
                message = format!("key `{key}`: {message}");
            }
        }
        // Name the table too: `unknown field` alone does not say which section it was in.
        if let Some(table) = table_of_line(text, line).filter(|t| !message.contains(t.as_str())) {
            message = format!("in [{table}]: {message}");
        }
        ConfigError::Parse {
            file: file.to_path_buf(),
            line,
            column,
            message,
        }
    }
}

/// The table (`a.b` of a `[a.b]` or `[[a.b]]` header) that 1-based `line` of `text` is in;
/// `None` before the first header.
fn table_of_line(text: &str, line: usize) -> Option<String> {
    text.lines()
        .take(line)
        .filter_map(|l| l.trim().strip_prefix('['))
        .last()
        .map(|h| {
            h.trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
                .to_string()
        })
        .filter(|t| !t.is_empty())
}

/// The 1-based line where `field` (`a.b.key`) is set in `text`: the line `key = ...` inside the
/// table `[a.b]` (or `[[a.b]]`), or the table header itself when the key is a table.
pub fn locate_key(text: &str, field: &str) -> Option<usize> {
    let (table, key) = match field.rsplit_once('.') {
        Some((t, k)) => (t, k),
        None => ("", field),
    };
    let mut current = String::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if let Some(h) = line.strip_prefix('[') {
            let name = h
                .trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim();
            current = name.to_string();
            if current == field {
                return Some(i + 1);
            }
            continue;
        }
        if current == table {
            if let Some((k, _)) = line.split_once('=') {
                if k.trim().trim_matches('"') == key {
                    return Some(i + 1);
                }
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locates_keys_in_tables() {
        let t = "a = 1\n[controller]\nbeta1 = 0.1\n[perception.zones]\n tau_s = 2\n[[sensors]]\nid = \"x\"\n";
        assert_eq!(locate_key(t, "a"), Some(1));
        assert_eq!(locate_key(t, "controller.beta1"), Some(3));
        assert_eq!(locate_key(t, "perception.zones.tau_s"), Some(5));
        assert_eq!(locate_key(t, "sensors.id"), Some(7));
        assert_eq!(locate_key(t, "controller.beta2"), None);
    }

    #[test]
    fn a_parse_error_names_the_table_it_is_in() {
        let text = "[tick]\nrate_hz = 20.0\n\n[controller]\nbeta1 = 0.4\nbetta2 = 0.9\n";
        let e = toml::from_str::<crate::config::Config>(text).unwrap_err();
        let msg = ConfigError::parse(Path::new("c.toml"), text, &e).to_string();
        assert!(msg.starts_with("c.toml:6:1: in [controller]: "), "{msg}");
        assert!(msg.contains("betta2"), "{msg}");
        assert_eq!(table_of_line("a = 1\n[x.y]\nb = 2\n", 1), None);
        assert_eq!(
            table_of_line("a = 1\n[[x.y]]\nb = 2\n", 3).as_deref(),
            Some("x.y")
        );
    }

    #[test]
    fn line_and_column() {
        assert_eq!(line_col("ab\ncd", 4), (2, 2));
        assert_eq!(line_col("ab", 0), (1, 1));
    }
}
