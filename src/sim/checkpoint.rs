//! One versioned, bounds-checked binary codec for solver checkpoints and bake frame states.
//!
//! Layout: `SPLATBAK` magic, a 4-byte kind tag (`b"CPU "`, `b"GPU "`, …), a u32 format
//! version, then fields in write order, little-endian. Arrays carry their element count, and a
//! reader checks each count against what the caller expects and against the bytes left before
//! allocating, so a damaged or foreign file is an error naming what is wrong, never a panic.

use crate::sim::SimError;

const MAGIC: &[u8; 8] = b"SPLATBAK";
/// Bumped whenever any kind's field order changes; older files are refused, not misread.
pub const VERSION: u32 = 3;

/// Builds a checkpoint of one kind.
pub struct CheckpointWriter {
    buf: Vec<u8>,
}

impl CheckpointWriter {
    pub fn new(kind: &[u8; 4], capacity: usize) -> Self {
        let mut buf = Vec::with_capacity(16 + capacity);
        buf.extend_from_slice(MAGIC);
        buf.extend_from_slice(kind);
        buf.extend_from_slice(&VERSION.to_le_bytes());
        CheckpointWriter { buf }
    }
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A counted array of plain values.
    pub fn pods<T: bytemuck::Pod>(&mut self, values: &[T]) -> &mut Self {
        self.u64(values.len() as u64);
        self.buf.extend_from_slice(bytemuck::cast_slice(values));
        self
    }
    /// Counted raw bytes (a nested checkpoint, JSON).
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.pods(b)
    }
    pub fn finish(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.buf)
    }
}

/// Reads a checkpoint of one kind, field by field, in write order.
pub struct CheckpointReader<'a> {
    b: &'a [u8],
    at: usize,
}

fn err(message: String) -> SimError {
    SimError::Checkpoint(message)
}

impl<'a> CheckpointReader<'a> {
    /// Checks magic, kind and version.
    pub fn new(bytes: &'a [u8], kind: &[u8; 4]) -> Result<Self, SimError> {
        let what = String::from_utf8_lossy(kind).trim().to_string();
        if bytes.len() < 16 || &bytes[..8] != MAGIC {
            return Err(err(format!("not a splatbake {what} checkpoint (bad magic or truncated header)")));
        }
        if &bytes[8..12] != kind {
            let found = String::from_utf8_lossy(&bytes[8..12]).trim().to_string();
            return Err(err(format!("a {found} checkpoint, expected {what}")));
        }
        let version = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]);
        if version != VERSION {
            return Err(err(format!("{what} checkpoint format version {version}, this splatbake reads {VERSION}")));
        }
        Ok(CheckpointReader { b: bytes, at: 16 })
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], SimError> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or_else(|| err(format!("truncated at byte {} (need {n} more)", self.at)))?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn arr<const N: usize>(&mut self) -> Result<[u8; N], SimError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    pub fn u8(&mut self) -> Result<u8, SimError> {
        Ok(self.arr::<1>()?[0])
    }
    pub fn u32(&mut self) -> Result<u32, SimError> {
        Ok(u32::from_le_bytes(self.arr()?))
    }
    pub fn u64(&mut self) -> Result<u64, SimError> {
        Ok(u64::from_le_bytes(self.arr()?))
    }
    pub fn f32(&mut self) -> Result<f32, SimError> {
        Ok(f32::from_le_bytes(self.arr()?))
    }
    pub fn f64(&mut self) -> Result<f64, SimError> {
        Ok(f64::from_le_bytes(self.arr()?))
    }
    /// A counted array that must hold exactly `expected` values (`None`: any count the bytes hold).
    pub fn pods<T: bytemuck::Pod>(&mut self, what: &str, expected: Option<usize>) -> Result<Vec<T>, SimError> {
        let count = self.u64()?;
        let size = std::mem::size_of::<T>() as u64;
        if let Some(e) = expected.filter(|&e| e as u64 != count) {
            return Err(err(format!("{what}: {count} entries, expected {e}")));
        }
        let left = (self.b.len() - self.at) as u64;
        if count.checked_mul(size).is_none_or(|b| b > left) {
            return Err(err(format!("{what}: {count} entries do not fit in the {left} bytes left")));
        }
        Ok(bytemuck::pod_collect_to_vec(self.take((count * size) as usize)?))
    }
    pub fn bytes(&mut self, what: &str) -> Result<Vec<u8>, SimError> {
        self.pods(what, None)
    }
    /// Refuses trailing bytes: a checkpoint is read whole or not at all.
    pub fn finish(&self) -> Result<(), SimError> {
        if self.at != self.b.len() {
            return Err(err(format!("{} trailing bytes after the last field", self.b.len() - self.at)));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<u8> {
        CheckpointWriter::new(b"TEST", 64).u32(7).f64(0.25).pods(&[[1.0f32, 2.0, 3.0]; 2]).bytes(b"{}").finish()
    }

    #[test]
    fn round_trips_in_write_order() {
        let b = sample();
        let mut r = CheckpointReader::new(&b, b"TEST").unwrap();
        assert_eq!(r.u32().unwrap(), 7);
        assert_eq!(r.f64().unwrap(), 0.25);
        assert_eq!(r.pods::<[f32; 3]>("x", Some(2)).unwrap(), vec![[1.0, 2.0, 3.0]; 2]);
        assert_eq!(r.bytes("json").unwrap(), b"{}");
        r.finish().unwrap();
    }

    #[test]
    fn refuses_other_kinds_versions_counts_and_every_truncation() {
        let b = sample();
        assert!(CheckpointReader::new(&b, b"CPU ").err().unwrap().to_string().contains("TEST checkpoint"));
        let mut old = b.clone();
        old[12] = 1;
        assert!(CheckpointReader::new(&old, b"TEST").err().unwrap().to_string().contains("version 1"));
        let mut r = CheckpointReader::new(&b, b"TEST").unwrap();
        r.u32().unwrap();
        r.f64().unwrap();
        assert!(r.pods::<[f32; 3]>("x", Some(3)).unwrap_err().to_string().contains("expected 3"));
        // A count that claims more than the file holds is refused before allocating.
        let mut huge = b.clone();
        huge[28..36].copy_from_slice(&u64::MAX.to_le_bytes());
        let mut r = CheckpointReader::new(&huge, b"TEST").unwrap();
        r.u32().unwrap();
        r.f64().unwrap();
        assert!(r.pods::<[f32; 3]>("x", None).is_err());
        for cut in 0..b.len() {
            let read = || -> Result<(), SimError> {
                let mut r = CheckpointReader::new(&b[..cut], b"TEST")?;
                r.u32()?;
                r.f64()?;
                r.pods::<[f32; 3]>("x", Some(2))?;
                r.bytes("json")?;
                r.finish()
            };
            assert!(read().is_err(), "a file cut at {cut} bytes was accepted");
        }
    }
}
