//! The first unknown channel or sensor id seen since the tick side last looked, kept in a fixed
//! buffer so the receive side notes it without allocating; the event log names it
//! ([`crate::run::EventLog`]).

use std::sync::Mutex;

/// Bytes of a name kept (longer names are cut at a character boundary).
pub const FIRST_NAME_BYTES: usize = 64;

/// A name held by value: at most [`FIRST_NAME_BYTES`] bytes of UTF-8.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Name {
    bytes: [u8; FIRST_NAME_BYTES],
    len: usize,
}

impl Default for Name {
    fn default() -> Self {
        Self {
            bytes: [0; FIRST_NAME_BYTES],
            len: 0,
        }
    }
}

impl Name {
    /// `text`, cut to at most [`FIRST_NAME_BYTES`] bytes at a character boundary.
    pub fn new(text: &str) -> Self {
        let mut len = text.len().min(FIRST_NAME_BYTES);
        while !text.is_char_boundary(len) {
            len -= 1;
        }
        let mut name = Self::default();
        name.bytes[..len].copy_from_slice(&text.as_bytes()[..len]);
        name.len = len;
        name
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        // Only whole characters of a `&str` are ever copied in.
        std::str::from_utf8(&self.bytes[..self.len]).unwrap_or_default()
    }
}

/// The first name noted since the last [`FirstName::take`].
#[derive(Debug, Default)]
pub struct FirstName(Mutex<Option<Name>>);

impl FirstName {
    /// Keep `text` unless a name is already waiting to be taken.
    pub fn note(&self, text: &str) {
        let mut slot = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if slot.is_none() {
            *slot = Some(Name::new(text));
        }
    }

    /// The name noted first since the last call, if any; the next one noted is kept again.
    pub fn take(&self) -> Option<Name> {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_first_name_until_taken_and_cuts_long_names_at_a_character() {
        let f = FirstName::default();
        assert_eq!(f.take(), None);
        f.note("ROGUE");
        f.note("OTHER");
        assert_eq!(f.take().unwrap().as_str(), "ROGUE");
        assert_eq!(f.take(), None);
        f.note("OTHER");
        assert_eq!(f.take().unwrap().as_str(), "OTHER");
        let long = format!("{}é", "x".repeat(FIRST_NAME_BYTES - 1));
        assert_eq!(Name::new(&long).as_str(), "x".repeat(FIRST_NAME_BYTES - 1));
    }
}
