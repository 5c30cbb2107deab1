//! Minimal JSON output for messages ([`LcmMessage::write_json`](crate::LcmMessage::write_json)),
//! without a serde dependency. Floats are written as the exact decimal of their value
//! (`f32` widened to `f64` first, shortest round-trip form), so any JSON reader that parses
//! doubles correctly gets the exact value back; non-finite floats become the strings
//! `"NaN"`, `"Infinity"` and `"-Infinity"`.

use std::fmt::Write as _;

/// A value that can be written as JSON.
pub trait ToJson {
    /// Appends `self` as one JSON value to `out`.
    fn write_json(&self, out: &mut String);
}

macro_rules! int_json {
    ($($t:ty),*) => {$(
        impl ToJson for $t {
            fn write_json(&self, out: &mut String) {
                let _ = write!(out, "{self}");
            }
        }
    )*};
}
int_json!(i8, i16, i32, i64, u8);

fn float(out: &mut String, v: f64) {
    if v.is_nan() {
        out.push_str("\"NaN\"");
    } else if v.is_infinite() {
        out.push_str(if v > 0.0 {
            "\"Infinity\""
        } else {
            "\"-Infinity\""
        });
    } else {
        // Debug gives the shortest representation that round-trips, always with a `.` or `e`.
        let _ = write!(out, "{v:?}");
    }
}

impl ToJson for f32 {
    fn write_json(&self, out: &mut String) {
        float(out, f64::from(*self));
    }
}

impl ToJson for f64 {
    fn write_json(&self, out: &mut String) {
        float(out, *self);
    }
}

impl ToJson for bool {
    fn write_json(&self, out: &mut String) {
        out.push_str(if *self { "true" } else { "false" });
    }
}

impl ToJson for String {
    fn write_json(&self, out: &mut String) {
        string(out, self);
    }
}

impl<T: ToJson> ToJson for Vec<T> {
    fn write_json(&self, out: &mut String) {
        self.as_slice().write_json(out);
    }
}

impl<T: ToJson, const N: usize> ToJson for [T; N] {
    fn write_json(&self, out: &mut String) {
        self.as_slice().write_json(out);
    }
}

impl<T: ToJson> ToJson for [T] {
    fn write_json(&self, out: &mut String) {
        out.push('[');
        for (i, x) in self.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            x.write_json(out);
        }
        out.push(']');
    }
}

/// Writes `s` as a JSON string literal.
pub fn string(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

/// Writes one JSON object field by field.
pub struct ObjectWriter<'a> {
    out: &'a mut String,
    first: bool,
}

impl<'a> ObjectWriter<'a> {
    /// Starts an object: appends `{` to `out`.
    pub fn new(out: &'a mut String) -> Self {
        out.push('{');
        ObjectWriter { out, first: true }
    }

    /// Appends the member `name: value` (with the separating comma after the first).
    pub fn field<T: ToJson + ?Sized>(&mut self, name: &str, value: &T) {
        if !self.first {
            self.out.push(',');
        }
        self.first = false;
        string(self.out, name);
        self.out.push(':');
        value.write_json(self.out);
    }

    /// Closes the object: appends `}`.
    pub fn end(self) {
        self.out.push('}');
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_and_strings() {
        let mut s = String::new();
        let mut o = ObjectWriter::new(&mut s);
        o.field("a", &0.1f32);
        o.field("b", &f64::NAN);
        o.field("c", &vec![1i8, -2]);
        o.field("d", &"q\"\\\u{1}".to_string());
        o.end();
        assert_eq!(
            s,
            r#"{"a":0.10000000149011612,"b":"NaN","c":[1,-2],"d":"q\"\\\u0001"}"#
        );
    }
}
