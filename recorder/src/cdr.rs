//! Plain little-endian CDR (XCDR1, the `cdr` MCAP message encoding of ROS 2): a 4-byte
//! encapsulation header `00 01 00 00`, then the fields in order, each primitive aligned to its
//! own size (at most 8) counted from the end of the header. Fixed arrays have no length prefix;
//! a string is a `uint32` length that counts a terminating NUL, its bytes and the NUL.
//!
//! [`CdrCodec`] is one direction of a message's codec: a message lists its fields once, in wire
//! order, against it (`format::LogMessage::fields`); [`CdrWriter`] and [`CdrReader`] implement
//! it, so encoding and decoding follow from the same list.

use std::convert::Infallible;

/// The encapsulation header of little-endian plain CDR.
pub const HEADER_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a CDR payload does not decode.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    #[error("payload of {len} bytes ends inside a field at byte {at}")]
    Eof { at: usize, len: usize },
    #[error("unsupported CDR encapsulation {0:02x?} (expected little-endian plain CDR 00 01)")]
    Encapsulation([u8; 2]),
    #[error("string at byte {at}: {reason}")]
    BadString { at: usize, reason: &'static str },
    #[error("field {field}: {reason}")]
    BadValue { field: &'static str, reason: String },
}

/// Appends CDR to a buffer.
pub struct CdrWriter<'a> {
    buf: &'a mut Vec<u8>,
    origin: usize,
}

impl<'a> CdrWriter<'a> {
    /// Clears `buf` and writes the encapsulation header.
    pub fn new(buf: &'a mut Vec<u8>) -> Self {
        buf.clear();
        buf.extend_from_slice(&HEADER_LE);
        Self {
            buf,
            origin: HEADER_LE.len(),
        }
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - self.origin;
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn f64s(&mut self, v: &[f64]) -> &mut Self {
        for &x in v {
            self.f64(x);
        }
        self
    }

    /// `builtin_interfaces/Time` from nanoseconds: `int32 sec` (saturating), `uint32 nanosec`.
    pub fn time(&mut self, ns: u64) -> &mut Self {
        let sec = i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX);
        self.i32(sec).u32((ns % 1_000_000_000) as u32)
    }

    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }
}

/// Reads CDR written by [`CdrWriter`] (or any little-endian plain CDR encoder).
pub struct CdrReader<'a> {
    data: &'a [u8],
    pos: usize,
    /// Schema fields still in the payload ([`CdrReader::with_fields`]); `usize::MAX`: all.
    fields_left: usize,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header.
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        if data.len() < 4 {
            return Err(CdrError::Eof {
                at: 0,
                len: data.len(),
            });
        }
        if data[0..2] != HEADER_LE[0..2] {
            return Err(CdrError::Encapsulation([data[0], data[1]]));
        }
        Ok(Self {
            data: &data[4..],
            pos: 0,
            fields_left: usize::MAX,
        })
    }

    /// Reads only the first `n` schema fields as a [`CdrCodec`]: the payload was written with
    /// an older schema that ends there (fields are only ever appended); the fields after it keep
    /// the values they had (the message's defaults).
    pub fn with_fields(mut self, n: usize) -> Self {
        self.fields_left = n;
        self
    }

    /// Whether the next `k` schema fields are in the payload, counting them off.
    fn present(&mut self, k: usize) -> Result<bool, CdrError> {
        match self.fields_left {
            0 => Ok(false),
            n if n < k => Err(CdrError::BadValue {
                field: "schema",
                reason: "the log's schema ends between a string's length and its text".into(),
            }),
            n => {
                self.fields_left = n - k;
                Ok(true)
            }
        }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        let pad = (n - self.pos % n) % n;
        let start = self.pos + pad;
        let end = start.checked_add(n).filter(|&e| e <= self.data.len());
        match end {
            Some(end) => {
                self.pos = end;
                Ok(&self.data[start..end])
            }
            None => Err(CdrError::Eof {
                at: start + 4,
                len: self.data.len() + 4,
            }),
        }
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        let bytes = self.take(N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    pub fn u32(&mut self) -> Result<u32, CdrError> {
        self.array::<4>().map(u32::from_le_bytes)
    }

    pub fn i32(&mut self) -> Result<i32, CdrError> {
        self.array::<4>().map(i32::from_le_bytes)
    }

    pub fn u64(&mut self) -> Result<u64, CdrError> {
        self.array::<8>().map(u64::from_le_bytes)
    }

    pub fn f64(&mut self) -> Result<f64, CdrError> {
        self.array::<8>().map(f64::from_le_bytes)
    }

    pub fn f64x3(&mut self) -> Result<[f64; 3], CdrError> {
        Ok([self.f64()?, self.f64()?, self.f64()?])
    }

    /// `builtin_interfaces/Time` as nanoseconds (negative seconds read as 0). `nanosec` must be
    /// below one second, as the message defines it: a larger one would name a time past what
    /// `int32 sec` can hold, which [`CdrWriter::time`] could not write back.
    pub fn time(&mut self) -> Result<u64, CdrError> {
        let sec = self.i32()?;
        let nanosec = self.u32()?;
        if nanosec >= 1_000_000_000 {
            return Err(CdrError::BadValue {
                field: "builtin_interfaces/Time nanosec",
                reason: format!("{nanosec} is not below 1000000000"),
            });
        }
        Ok(u64::try_from(sec).unwrap_or(0) * 1_000_000_000 + u64::from(nanosec))
    }

    /// A string (without its NUL), at most `max` bytes, valid UTF-8.
    pub fn string(&mut self, max: usize) -> Result<&'a str, CdrError> {
        let len = self.u32()? as usize;
        let at = self.pos + 4;
        if len == 0 {
            return Err(CdrError::BadString {
                at,
                reason: "length 0 (no terminating NUL)",
            });
        }
        if len - 1 > max {
            return Err(CdrError::BadString {
                at,
                reason: "longer than the field allows",
            });
        }
        let end = self.pos.checked_add(len).filter(|&e| e <= self.data.len());
        let Some(end) = end else {
            return Err(CdrError::Eof {
                at,
                len: self.data.len() + 4,
            });
        };
        let bytes = &self.data[self.pos..end - 1];
        if self.data[end - 1] != 0 {
            return Err(CdrError::BadString {
                at,
                reason: "no terminating NUL",
            });
        }
        self.pos = end;
        std::str::from_utf8(bytes).map_err(|_| CdrError::BadString {
            at,
            reason: "not UTF-8",
        })
    }
}

/// One direction of a field-by-field CDR codec, named by the ROS 2 types of the fields. Each
/// method is shown a field of the message in place: [`CdrWriter`] writes its value,
/// [`CdrReader`] overwrites it with the value read.
pub trait CdrCodec {
    /// [`Infallible`] for writing, [`CdrError`] for reading.
    type Error;
    fn uint32(&mut self, v: &mut u32) -> Result<(), Self::Error>;
    fn uint64(&mut self, v: &mut u64) -> Result<(), Self::Error>;
    fn float64(&mut self, v: &mut f64) -> Result<(), Self::Error>;
    /// A fixed array `float64[N]`, `N = v.len()`.
    fn float64_array(&mut self, v: &mut [f64]) -> Result<(), Self::Error>;
    /// A `builtin_interfaces/Time` from (into) a nanosecond stamp, see [`CdrWriter::time`].
    fn builtin_time(&mut self, ns: &mut u64) -> Result<(), Self::Error>;
    /// A `uint32` byte count `len` followed by a `string` of the first `len` bytes of `text`
    /// (UTF-8, at most `text.len()` bytes; writing keeps the valid prefix of anything else, so
    /// the two always agree). Reading checks that they agree and names `len_field` if not.
    fn counted_string(
        &mut self,
        len_field: &'static str,
        len: &mut u32,
        text: &mut [u8],
    ) -> Result<(), Self::Error>;
    /// A `string` that is always `value`: written as is; read (at most `max` bytes) and dropped.
    fn constant_string(&mut self, value: &'static str, max: usize) -> Result<(), Self::Error>;
}

impl CdrCodec for CdrWriter<'_> {
    type Error = Infallible;
    fn uint32(&mut self, v: &mut u32) -> Result<(), Infallible> {
        self.u32(*v);
        Ok(())
    }
    fn uint64(&mut self, v: &mut u64) -> Result<(), Infallible> {
        self.u64(*v);
        Ok(())
    }
    fn float64(&mut self, v: &mut f64) -> Result<(), Infallible> {
        self.f64(*v);
        Ok(())
    }
    fn float64_array(&mut self, v: &mut [f64]) -> Result<(), Infallible> {
        self.f64s(v);
        Ok(())
    }
    fn builtin_time(&mut self, ns: &mut u64) -> Result<(), Infallible> {
        self.time(*ns);
        Ok(())
    }
    fn counted_string(
        &mut self,
        _len_field: &'static str,
        len: &mut u32,
        text: &mut [u8],
    ) -> Result<(), Infallible> {
        let mut n = (*len as usize).min(text.len());
        if let Err(e) = std::str::from_utf8(&text[..n]) {
            // Never a payload that does not read back: keep the valid UTF-8 prefix.
            n = e.valid_up_to();
        }
        self.u32(n as u32).u32(n as u32 + 1);
        self.buf.extend_from_slice(&text[..n]);
        self.buf.push(0);
        Ok(())
    }
    fn constant_string(&mut self, value: &'static str, _max: usize) -> Result<(), Infallible> {
        self.string(value);
        Ok(())
    }
}

impl CdrCodec for CdrReader<'_> {
    type Error = CdrError;
    fn uint32(&mut self, v: &mut u32) -> Result<(), CdrError> {
        if !self.present(1)? {
            return Ok(());
        }
        *v = self.u32()?;
        Ok(())
    }
    fn uint64(&mut self, v: &mut u64) -> Result<(), CdrError> {
        if !self.present(1)? {
            return Ok(());
        }
        *v = self.u64()?;
        Ok(())
    }
    fn float64(&mut self, v: &mut f64) -> Result<(), CdrError> {
        if !self.present(1)? {
            return Ok(());
        }
        *v = self.f64()?;
        Ok(())
    }
    fn float64_array(&mut self, v: &mut [f64]) -> Result<(), CdrError> {
        if !self.present(1)? {
            return Ok(());
        }
        for x in v {
            *x = self.f64()?;
        }
        Ok(())
    }
    fn builtin_time(&mut self, ns: &mut u64) -> Result<(), CdrError> {
        if !self.present(1)? {
            return Ok(());
        }
        *ns = self.time()?;
        Ok(())
    }
    fn counted_string(
        &mut self,
        len_field: &'static str,
        len: &mut u32,
        text: &mut [u8],
    ) -> Result<(), CdrError> {
        if !self.present(2)? {
            return Ok(());
        }
        *len = self.u32()?;
        let s = self.string(text.len())?;
        if *len as usize != s.len() {
            return Err(CdrError::BadValue {
                field: len_field,
                reason: format!("{len} but the text has {} bytes", s.len()),
            });
        }
        text[..s.len()].copy_from_slice(s.as_bytes());
        Ok(())
    }
    fn constant_string(&mut self, _value: &'static str, max: usize) -> Result<(), CdrError> {
        if !self.present(1)? {
            return Ok(());
        }
        self.string(max).map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_counts_from_after_the_header() {
        let mut buf = Vec::new();
        CdrWriter::new(&mut buf).u32(7).u64(9).string("ab").f64(1.0);
        // header, u32 at 0, pad 4, u64 at 8, string length at 16, "ab\0" at 20..23, pad to 24.
        let mut expect = vec![0, 1, 0, 0, 7, 0, 0, 0, 0, 0, 0, 0];
        expect.extend_from_slice(&9u64.to_le_bytes());
        expect.extend_from_slice(&3u32.to_le_bytes());
        expect.extend_from_slice(b"ab\0\0");
        expect.extend_from_slice(&1.0f64.to_le_bytes());
        assert_eq!(buf, expect);
        let mut r = CdrReader::new(&buf).expect("header");
        assert_eq!(r.u32(), Ok(7));
        assert_eq!(r.u64(), Ok(9));
        assert_eq!(r.string(10), Ok("ab"));
        assert_eq!(r.f64(), Ok(1.0));
        assert!(matches!(r.u32(), Err(CdrError::Eof { .. })));
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(CdrReader::new(&[0, 1]).is_err());
        assert!(matches!(
            CdrReader::new(&[0, 0, 0, 0]),
            Err(CdrError::Encapsulation(_))
        ));
        let mut buf = Vec::new();
        CdrWriter::new(&mut buf).u32(u32::MAX);
        assert!(
            CdrReader::new(&buf)
                .expect("header")
                .string(usize::MAX)
                .is_err()
        );
        let mut buf = Vec::new();
        CdrWriter::new(&mut buf).u32(0);
        assert!(CdrReader::new(&buf).expect("header").string(10).is_err());
    }

    /// Found by the fuzzer: sec = i32::MAX with nanosec past a second decoded to a stamp the
    /// writer saturates, so the message did not survive a round trip.
    #[test]
    fn time_with_nanosec_past_a_second_is_an_error() {
        for (sec, nanosec) in [(i32::MAX, 1_403_060_223u32), (5, 1_000_000_000), (0, u32::MAX)] {
            let mut buf = Vec::new();
            CdrWriter::new(&mut buf).i32(sec).u32(nanosec);
            let got = CdrReader::new(&buf).expect("header").time();
            assert!(
                matches!(&got, Err(CdrError::BadValue { reason, .. }) if reason.contains(&nanosec.to_string())),
                "{sec} s {nanosec} ns: {got:?}"
            );
        }
        let mut buf = Vec::new();
        CdrWriter::new(&mut buf).time(i32::MAX as u64 * 1_000_000_000 + 999_999_999);
        assert_eq!(
            CdrReader::new(&buf).expect("header").time(),
            Ok(i32::MAX as u64 * 1_000_000_000 + 999_999_999)
        );
    }

    #[test]
    fn time_splits_seconds() {
        let mut buf = Vec::new();
        CdrWriter::new(&mut buf).time(1_700_000_000_123_456_789);
        assert_eq!(&buf[4..8], &1_700_000_000i32.to_le_bytes());
        assert_eq!(&buf[8..12], &123_456_789u32.to_le_bytes());
        assert_eq!(
            CdrReader::new(&buf).expect("header").time(),
            Ok(1_700_000_000_123_456_789)
        );
    }
}
