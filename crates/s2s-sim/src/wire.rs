//! The byte format between an [`crate::EnvPool`] and its environment processes: length-framed
//! messages of little-endian numbers. Every count is checked against the bytes that are left
//! before anything is allocated, so a garbled message is an error, never a huge allocation.

use std::io::{Read, Write};

/// The most bytes one message may have (an observation of 64 environments at 640x480 is
/// about 120 MB).
pub(crate) const MAX_MESSAGE: usize = 1 << 30;

#[derive(Default)]
pub(crate) struct Enc(pub(crate) Vec<u8>);

impl Enc {
    pub(crate) fn u8(&mut self, v: u8) {
        self.0.push(v);
    }

    pub(crate) fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    pub(crate) fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    pub(crate) fn index(&mut self, v: usize) {
        self.u32(u32::try_from(v).expect("counts and indices fit 32 bits"));
    }

    pub(crate) fn f64s(&mut self, values: &[f64]) {
        self.index(values.len());
        for v in values {
            self.0.extend_from_slice(&v.to_le_bytes());
        }
    }

    pub(crate) fn f32s(&mut self, values: &[f32]) {
        self.index(values.len());
        for v in values {
            self.0.extend_from_slice(&v.to_le_bytes());
        }
    }

    pub(crate) fn bytes(&mut self, values: &[u8]) {
        self.index(values.len());
        self.0.extend_from_slice(values);
    }

    pub(crate) fn str(&mut self, value: &str) {
        self.bytes(value.as_bytes());
    }
}

pub(crate) struct Dec<'a> {
    rest: &'a [u8],
}

pub(crate) type Garbled = String;

impl<'a> Dec<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Dec<'a> {
        Dec { rest: bytes }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], Garbled> {
        if n > self.rest.len() {
            return Err(format!("the message ends early ({} bytes wanted, {} left)", n, self.rest.len()));
        }
        let (head, tail) = self.rest.split_at(n);
        self.rest = tail;
        Ok(head)
    }

    pub(crate) fn u8(&mut self) -> Result<u8, Garbled> {
        Ok(self.take(1)?[0])
    }

    pub(crate) fn u32(&mut self) -> Result<u32, Garbled> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }

    pub(crate) fn u64(&mut self) -> Result<u64, Garbled> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }

    pub(crate) fn index(&mut self) -> Result<usize, Garbled> {
        Ok(self.u32()? as usize)
    }

    /// A count of items of at least `item_bytes` each, checked against what is left.
    pub(crate) fn count(&mut self, item_bytes: usize) -> Result<usize, Garbled> {
        let n = self.index()?;
        if n.saturating_mul(item_bytes.max(1)) > self.rest.len() {
            return Err(format!("a count of {n} items does not fit the {} bytes left", self.rest.len()));
        }
        Ok(n)
    }

    pub(crate) fn f64s(&mut self) -> Result<Vec<f64>, Garbled> {
        let n = self.count(8)?;
        Ok(self.take(8 * n)?.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes"))).collect())
    }

    pub(crate) fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], Garbled> {
        let values = self.f64s()?;
        let n = values.len();
        values.try_into().map_err(|_| format!("{n} values where {N} belong"))
    }

    pub(crate) fn f32s(&mut self) -> Result<Vec<f32>, Garbled> {
        let n = self.count(4)?;
        Ok(self.take(4 * n)?.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes"))).collect())
    }

    pub(crate) fn bytes(&mut self) -> Result<Vec<u8>, Garbled> {
        let n = self.count(1)?;
        Ok(self.take(n)?.to_vec())
    }

    pub(crate) fn string(&mut self) -> Result<String, Garbled> {
        String::from_utf8(self.bytes()?).map_err(|_| "a text is not UTF-8".to_string())
    }

    pub(crate) fn finish(self) -> Result<(), Garbled> {
        if self.rest.is_empty() { Ok(()) } else { Err(format!("{} bytes follow the message's end", self.rest.len())) }
    }
}

/// Writes one message: its length, then its bytes.
pub(crate) fn write_message(out: &mut impl Write, message: &Enc) -> std::io::Result<()> {
    let length = u32::try_from(message.0.len())
        .ok()
        .filter(|&n| n as usize <= MAX_MESSAGE)
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("a message of {} bytes is over the limit", message.0.len())))?;
    out.write_all(&length.to_le_bytes())?;
    out.write_all(&message.0)?;
    out.flush()
}

/// Reads one message; `Ok(None)` at a clean end of the stream (before a message began).
pub(crate) fn read_message(input: &mut impl Read) -> std::io::Result<Option<Vec<u8>>> {
    let mut length = [0u8; 4];
    let mut filled = 0;
    while filled < 4 {
        match input.read(&mut length[filled..]) {
            Ok(0) if filled == 0 => return Ok(None),
            Ok(0) => return Err(std::io::ErrorKind::UnexpectedEof.into()),
            Ok(n) => filled += n,
            Err(error) if error.kind() == std::io::ErrorKind::Interrupted => {}
            Err(error) => return Err(error),
        }
    }
    let length = u32::from_le_bytes(length) as usize;
    if length > MAX_MESSAGE {
        return Err(std::io::Error::new(std::io::ErrorKind::InvalidData, format!("a message of {length} bytes is over the limit")));
    }
    let mut message = vec![0; length];
    input.read_exact(&mut message)?;
    Ok(Some(message))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_round_trip_and_garbage_is_refused() {
        let mut enc = Enc::default();
        enc.u8(7);
        enc.u32(123_456);
        enc.u64(u64::MAX - 3);
        enc.f64s(&[1.5, -0.0, f64::MIN_POSITIVE]);
        enc.f32s(&[0.25, 3.0]);
        enc.str("front");
        let mut framed = Vec::new();
        write_message(&mut framed, &enc).unwrap();
        let message = read_message(&mut framed.as_slice()).unwrap().unwrap();
        let mut dec = Dec::new(&message);
        assert_eq!(dec.u8().unwrap(), 7);
        assert_eq!(dec.u32().unwrap(), 123_456);
        assert_eq!(dec.u64().unwrap(), u64::MAX - 3);
        assert_eq!(dec.f64_array::<3>().unwrap().map(f64::to_bits), [1.5f64, -0.0, f64::MIN_POSITIVE].map(f64::to_bits));
        assert_eq!(dec.f32s().unwrap(), vec![0.25, 3.0]);
        assert_eq!(dec.string().unwrap(), "front");
        dec.finish().unwrap();
        // A count larger than the message, a truncated number, trailing bytes, a cut frame.
        let mut huge = Enc::default();
        huge.u32(u32::MAX);
        assert!(Dec::new(&huge.0).f64s().unwrap_err().contains("does not fit"));
        assert!(Dec::new(&[1, 2]).u32().unwrap_err().contains("ends early"));
        assert!(Dec::new(&[1]).finish().unwrap_err().contains("follow"));
        assert!(read_message(&mut &framed[..framed.len() - 1]).is_err());
        assert!(read_message(&mut &[][..]).unwrap().is_none());
        assert!(read_message(&mut &[0xff, 0xff, 0xff, 0xff][..]).is_err());
        // A wrong number of values for a fixed-size array.
        let mut two = Enc::default();
        two.f64s(&[1.0, 2.0]);
        assert!(Dec::new(&two.0).f64_array::<3>().unwrap_err().contains("2 values"));
    }
}
