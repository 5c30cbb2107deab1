//! Runtime support for the generated code: LCM's big-endian primitive encoding and a
//! bounds-checked reader. Not a public API (hidden from the docs); use
//! [`LcmMessage`](crate::LcmMessage).

use crate::DecodeError;

/// A cursor over an encoded message. Every read checks the bytes left first.
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// A reader at the start of `buf`.
    pub fn new(buf: &'a [u8]) -> Self {
        Reader { buf, pos: 0 }
    }

    /// Bytes not yet read.
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// Takes `n` bytes or reports `field` as truncated.
    pub fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], DecodeError> {
        let available = self.remaining();
        if n > available {
            return Err(DecodeError::Truncated {
                field,
                needed: n,
                available,
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], DecodeError> {
        let s = self.take(N, field)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    /// Reads and checks the 8-byte fingerprint.
    pub fn fingerprint(&mut self, expected: u64) -> Result<(), DecodeError> {
        let found = u64::from_be_bytes(self.array::<8>("fingerprint")?);
        if found != expected {
            return Err(DecodeError::BadFingerprint { expected, found });
        }
        Ok(())
    }

    /// Fails if bytes are left after the message.
    pub fn finish(&self, type_name: &'static str) -> Result<(), DecodeError> {
        if self.remaining() != 0 {
            return Err(DecodeError::Inconsistent {
                field: type_name,
                reason: "trailing bytes after the message",
            });
        }
        Ok(())
    }
}

/// A member type that LCM can encode.
pub trait Field: Default {
    /// The fewest bytes one value takes on the wire (bounds array pre-allocation).
    const MIN_WIRE_LEN: usize;
    /// Bytes this value takes on the wire.
    fn wire_len(&self) -> usize;
    /// Appends this value's encoding to `out`.
    fn put(&self, out: &mut Vec<u8>);
    /// Decodes into `self`, reusing its capacity where it has any.
    fn get_into(&mut self, r: &mut Reader<'_>, field: &'static str) -> Result<(), DecodeError>;

    /// Wire length of a slice.
    fn slice_wire_len(v: &[Self]) -> usize
    where
        Self: Sized,
    {
        v.iter().map(Field::wire_len).sum()
    }

    /// Writes a slice.
    fn put_slice(v: &[Self], out: &mut Vec<u8>)
    where
        Self: Sized,
    {
        for x in v {
            x.put(out);
        }
    }

    /// Decodes `n` elements into `v` (reusing its elements and capacity). The caller has
    /// checked that `n * MIN_WIRE_LEN` bytes are left.
    fn get_vec_into(
        v: &mut Vec<Self>,
        r: &mut Reader<'_>,
        n: usize,
        field: &'static str,
    ) -> Result<(), DecodeError>
    where
        Self: Sized,
    {
        v.truncate(n);
        for x in v.iter_mut() {
            x.get_into(r, field)?;
        }
        if v.len() < n {
            v.reserve(n - v.len());
            while v.len() < n {
                let mut x = Self::default();
                x.get_into(r, field)?;
                v.push(x);
            }
        }
        Ok(())
    }
}

macro_rules! numeric_field {
    ($($t:ty),*) => {$(
        impl Field for $t {
            const MIN_WIRE_LEN: usize = std::mem::size_of::<$t>();
            #[inline]
            fn wire_len(&self) -> usize {
                std::mem::size_of::<$t>()
            }
            #[inline]
            fn put(&self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_be_bytes());
            }
            #[inline]
            fn get_into(&mut self, r: &mut Reader<'_>, field: &'static str) -> Result<(), DecodeError> {
                *self = <$t>::from_be_bytes(r.array(field)?);
                Ok(())
            }
            fn slice_wire_len(v: &[Self]) -> usize {
                v.len() * std::mem::size_of::<$t>()
            }
            // Bulk paths: one resize / one bounds check per array instead of per element.
            fn put_slice(v: &[Self], out: &mut Vec<u8>) {
                const N: usize = std::mem::size_of::<$t>();
                let start = out.len();
                out.resize(start + v.len() * N, 0);
                for (c, x) in out[start..].chunks_exact_mut(N).zip(v) {
                    c.copy_from_slice(&x.to_be_bytes());
                }
            }
            fn get_vec_into(
                v: &mut Vec<Self>,
                r: &mut Reader<'_>,
                n: usize,
                field: &'static str,
            ) -> Result<(), DecodeError> {
                const N: usize = std::mem::size_of::<$t>();
                let bytes = r.take(n * N, field)?;
                v.clear();
                v.extend(bytes.chunks_exact(N).map(|c| {
                    let mut a = [0u8; N];
                    a.copy_from_slice(c);
                    <$t>::from_be_bytes(a)
                }));
                Ok(())
            }
        }
    )*};
}
numeric_field!(i8, i16, i32, i64, u8, f32, f64);

impl Field for bool {
    const MIN_WIRE_LEN: usize = 1;
    fn wire_len(&self) -> usize {
        1
    }
    fn put(&self, out: &mut Vec<u8>) {
        out.push(u8::from(*self));
    }
    /// Like lcm-gen's C and Python code: any non-zero byte is `true`.
    fn get_into(&mut self, r: &mut Reader<'_>, field: &'static str) -> Result<(), DecodeError> {
        *self = r.array::<1>(field)?[0] != 0;
        Ok(())
    }
}

/// Strings: int32 length including the NUL, the UTF-8 bytes, a NUL.
impl Field for String {
    const MIN_WIRE_LEN: usize = 5;
    fn wire_len(&self) -> usize {
        4 + self.len() + 1
    }
    fn put(&self, out: &mut Vec<u8>) {
        // An int32 length cannot exceed i32::MAX; a longer string (> 2 GiB) is cut so that
        // encoding still cannot fail and stays decodable.
        let n = self.len().min(i32::MAX as usize - 1);
        out.extend_from_slice(&((n + 1) as i32).to_be_bytes());
        out.extend_from_slice(&self.as_bytes()[..n]);
        out.push(0);
    }
    fn get_into(&mut self, r: &mut Reader<'_>, field: &'static str) -> Result<(), DecodeError> {
        let n = i32::from_be_bytes(r.array(field)?);
        if n < 1 {
            return Err(DecodeError::Inconsistent {
                field,
                reason: "string length below 1 (no room for the NUL)",
            });
        }
        let bytes = r.take(n as usize, field)?;
        let (body, nul) = bytes.split_at(bytes.len() - 1);
        if nul[0] != 0 {
            return Err(DecodeError::Inconsistent {
                field,
                reason: "string without NUL terminator",
            });
        }
        let s = std::str::from_utf8(body).map_err(|_| DecodeError::Inconsistent {
            field,
            reason: "string is not valid UTF-8",
        })?;
        self.clear();
        self.push_str(s);
        Ok(())
    }
}

/// Whether a `Vec` of `len` elements matches the length member value `count`.
pub fn len_matches(len: usize, count: i64) -> bool {
    usize::try_from(count).is_ok_and(|c| c == len)
}

fn count_usize(count: i64) -> usize {
    usize::try_from(count).unwrap_or(0)
}

/// Wire length of a variable-length array of `count` elements (missing ones as defaults).
pub fn array_len<T: Field>(v: &[T], count: i64) -> usize {
    let n = count_usize(count);
    T::slice_wire_len(&v[..n.min(v.len())]) + n.saturating_sub(v.len()) * T::default().wire_len()
}

/// Writes `count` elements of `v` (defaults for missing ones).
pub fn put_array<T: Field>(out: &mut Vec<u8>, v: &[T], count: i64) {
    let n = count_usize(count);
    T::put_slice(&v[..n.min(v.len())], out);
    if n > v.len() {
        let d = T::default();
        for _ in v.len()..n {
            d.put(out);
        }
    }
}

/// Decodes `count` elements into `v`, reusing its elements and capacity. Checks the count
/// against the bytes left before reserving anything.
pub fn get_array_into<T: Field>(
    v: &mut Vec<T>,
    r: &mut Reader<'_>,
    count: i64,
    field: &'static str,
) -> Result<(), DecodeError> {
    if count < 0 {
        return Err(DecodeError::Inconsistent {
            field,
            reason: "negative array length",
        });
    }
    let available = r.remaining();
    let needed = usize::try_from(count)
        .ok()
        .and_then(|n| n.checked_mul(T::MIN_WIRE_LEN))
        .unwrap_or(usize::MAX);
    if needed > available {
        return Err(DecodeError::Truncated {
            field,
            needed,
            available,
        });
    }
    T::get_vec_into(v, r, count as usize, field)
}

/// Wire length of a fixed-size array.
pub fn fixed_array_len<T: Field, const N: usize>(v: &[T; N]) -> usize {
    v.iter().map(Field::wire_len).sum()
}

/// Writes every element of a fixed-size array.
pub fn put_fixed_array<T: Field, const N: usize>(out: &mut Vec<u8>, v: &[T; N]) {
    for x in v {
        x.put(out);
    }
}

/// Decodes `N` elements into a fixed-size array, reusing each element's capacity.
pub fn get_fixed_array_into<T: Field, const N: usize>(
    v: &mut [T; N],
    r: &mut Reader<'_>,
    field: &'static str,
) -> Result<(), DecodeError> {
    for x in v.iter_mut() {
        x.get_into(r, field)?;
    }
    Ok(())
}
