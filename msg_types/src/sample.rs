//! Random messages for tests: every generated type implements [`Sample`], filling its fields
//! from a [`Sampler`] and keeping array lengths consistent with their length members.
//! [`ByteSampler`] draws from a byte string (what proptest generates and shrinks);
//! [`SeededSampler`] is a seeded generator for interop tests and benchmarks.

/// A source of field values.
pub trait Sampler {
    /// A value for an `int8_t` member.
    fn int8(&mut self) -> i8;
    /// A value for an `int16_t` member.
    fn int16(&mut self) -> i16;
    /// A value for an `int32_t` member.
    fn int32(&mut self) -> i32;
    /// A value for an `int64_t` member.
    fn int64(&mut self) -> i64;
    /// A value for a `float` member (finite or not, as the sampler's [`FloatMode`] says).
    fn float(&mut self) -> f32;
    /// A value for a `double` member (finite or not, as the sampler's [`FloatMode`] says).
    fn double(&mut self) -> f64;
    /// A value for a `boolean` member.
    fn boolean(&mut self) -> bool;
    /// A value for a `byte` member.
    fn byte(&mut self) -> u8;
    /// A value for a `string` member.
    fn string(&mut self) -> String;
    /// A variable array's length, at most `max` (the length member type's maximum).
    fn len(&mut self, max: usize) -> usize;
}

/// A type that can be filled from a [`Sampler`].
pub trait Sample: Sized {
    /// A message whose fields are drawn from `s` in member order, each variable array as
    /// long as the length member drawn for it.
    fn sample(s: &mut dyn Sampler) -> Self;
}

/// How floats are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FloatMode {
    /// Finite values only (messages compare equal with `PartialEq` after a round trip).
    Finite,
    /// Any bit pattern: NaNs with payloads, infinities, subnormals.
    AnyBits,
}

/// Draws from a seeded xorshift64* generator.
#[derive(Debug, Clone)]
pub struct SeededSampler {
    state: u64,
    /// Largest array length drawn.
    pub max_len: usize,
    /// Largest string length in bytes.
    pub max_string: usize,
    /// How `float` and `double` values are drawn.
    pub floats: FloatMode,
}

impl SeededSampler {
    /// A sampler seeded with `seed`: arrays of at most 64 elements, strings of at most 24
    /// bytes, finite floats.
    pub fn new(seed: u64) -> Self {
        SeededSampler {
            state: seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
            max_len: 64,
            max_string: 24,
            floats: FloatMode::Finite,
        }
    }

    /// The same sampler with arrays of at most `max_len` elements.
    pub fn with_max_len(mut self, max_len: usize) -> Self {
        self.max_len = max_len;
        self
    }

    /// The same sampler drawing floats as `floats` says.
    pub fn with_floats(mut self, floats: FloatMode) -> Self {
        self.floats = floats;
        self
    }

    /// The next raw 64-bit output of the generator (advances it).
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.state;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.state = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }

    fn f64_value(&mut self) -> f64 {
        // A mix of small, large, integral and special-ish values.
        match self.next_u64() % 8 {
            0 => 0.0,
            1 => -0.0,
            2 => (self.next_u64() % 2001) as f64 - 1000.0,
            3 => f64::from_bits(self.next_u64()),
            _ => (self.next_u64() as f64 / u64::MAX as f64 - 0.5) * 400.0,
        }
    }
}

fn finite_or_zero(v: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        1.5
    }
}

impl Sampler for SeededSampler {
    fn int8(&mut self) -> i8 {
        self.next_u64() as i8
    }
    fn int16(&mut self) -> i16 {
        self.next_u64() as i16
    }
    fn int32(&mut self) -> i32 {
        self.next_u64() as i32
    }
    fn int64(&mut self) -> i64 {
        self.next_u64() as i64
    }
    fn float(&mut self) -> f32 {
        match self.floats {
            FloatMode::AnyBits => f32::from_bits(self.next_u64() as u32),
            FloatMode::Finite => {
                let v = if self.next_u64() & 3 == 0 {
                    f64::from(f32::from_bits(self.next_u64() as u32))
                } else {
                    self.f64_value()
                };
                let v = v as f32;
                if v.is_finite() {
                    v
                } else {
                    0.25
                }
            }
        }
    }
    fn double(&mut self) -> f64 {
        match self.floats {
            FloatMode::AnyBits => f64::from_bits(self.next_u64()),
            FloatMode::Finite => finite_or_zero(self.f64_value()),
        }
    }
    fn boolean(&mut self) -> bool {
        self.next_u64() & 1 == 1
    }
    fn byte(&mut self) -> u8 {
        self.next_u64() as u8
    }
    fn string(&mut self) -> String {
        const ALPHABET: &[&str] = &[
            "a", "Z", "0", "_", " ", "-", "é", "ß", "→", "雷", "\"", "\\", "\n", "🚗",
        ];
        let n = self.below(self.max_string + 1);
        let mut s = String::new();
        for _ in 0..n {
            let i = self.below(ALPHABET.len());
            s.push_str(ALPHABET[i]);
        }
        s
    }
    fn len(&mut self, max: usize) -> usize {
        let cap = self.max_len.min(max);
        // Empty arrays and the largest allowed length come up often on purpose.
        match self.next_u64() % 6 {
            0 => 0,
            1 => cap,
            _ => self.below(cap + 1),
        }
    }
}

/// Draws from a byte string; once it is used up, every value is zero or empty. Shrinking
/// the bytes (as proptest does) shrinks the message.
#[derive(Debug, Clone)]
pub struct ByteSampler<'a> {
    bytes: &'a [u8],
    pos: usize,
    /// Largest array length drawn.
    pub max_len: usize,
    /// How `float` and `double` values are drawn.
    pub floats: FloatMode,
}

impl<'a> ByteSampler<'a> {
    /// A sampler drawing from `bytes`, with arrays of at most `max_len` elements and floats
    /// drawn as `floats` says.
    pub fn new(bytes: &'a [u8], max_len: usize, floats: FloatMode) -> Self {
        ByteSampler {
            bytes,
            pos: 0,
            max_len,
            floats,
        }
    }

    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0u8; N];
        for b in a.iter_mut() {
            if let Some(&x) = self.bytes.get(self.pos) {
                *b = x;
                self.pos += 1;
            }
        }
        a
    }
}

impl Sampler for ByteSampler<'_> {
    fn int8(&mut self) -> i8 {
        i8::from_be_bytes(self.take())
    }
    fn int16(&mut self) -> i16 {
        i16::from_be_bytes(self.take())
    }
    fn int32(&mut self) -> i32 {
        i32::from_be_bytes(self.take())
    }
    fn int64(&mut self) -> i64 {
        i64::from_be_bytes(self.take())
    }
    fn float(&mut self) -> f32 {
        let v = f32::from_be_bytes(self.take());
        match self.floats {
            FloatMode::AnyBits => v,
            FloatMode::Finite if v.is_finite() => v,
            FloatMode::Finite => 0.5,
        }
    }
    fn double(&mut self) -> f64 {
        let v = f64::from_be_bytes(self.take());
        match self.floats {
            FloatMode::AnyBits => v,
            FloatMode::Finite if v.is_finite() => v,
            FloatMode::Finite => 0.5,
        }
    }
    fn boolean(&mut self) -> bool {
        self.take::<1>()[0] & 1 == 1
    }
    fn byte(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn string(&mut self) -> String {
        let n = usize::from(self.take::<1>()[0] % 32);
        let bytes: Vec<u8> = (0..n).map(|_| self.take::<1>()[0]).collect();
        String::from_utf8_lossy(&bytes).into_owned()
    }
    fn len(&mut self, max: usize) -> usize {
        let raw = usize::from(u16::from_be_bytes(self.take()));
        raw % (self.max_len.min(max) + 1)
    }
}
