//! A minimal protobuf encoder: enough to write our few message types and their
//! `FileDescriptorSet` schemas by hand (wire format: varints, fixed32/64, length-delimited).
//!
//! Why not `prost`: the messages are four flat structs; a code generator, its build script and
//! `protoc` would cost more than these ~100 lines, and the descriptors we ship must match the
//! `.proto` text in `docs/caches.md` exactly, which is easiest to check when they are written out.

/// Appends protobuf fields to a byte buffer.
#[derive(Default, Debug, Clone)]
pub struct Encoder {
    pub buf: Vec<u8>,
}

const VARINT: u32 = 0;
const FIXED64: u32 = 1;
const LEN: u32 = 2;
const FIXED32: u32 = 5;

impl Encoder {
    pub fn new() -> Self {
        Self::default()
    }

    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.buf.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.buf.push(v as u8);
    }

    fn key(&mut self, field: u32, wire: u32) {
        self.varint(((field << 3) | wire) as u64);
    }

    /// uint32/uint64/int32 (non-negative)/enum/bool; proto3 skips zero.
    pub fn uint(&mut self, field: u32, v: u64) -> &mut Self {
        if v != 0 {
            self.key(field, VARINT);
            self.varint(v);
        }
        self
    }

    /// int64/int32 that may be negative (two's complement varint).
    pub fn int(&mut self, field: u32, v: i64) -> &mut Self {
        if v != 0 {
            self.key(field, VARINT);
            self.varint(v as u64);
        }
        self
    }

    pub fn fixed32(&mut self, field: u32, v: u32) -> &mut Self {
        if v != 0 {
            self.key(field, FIXED32);
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
        self
    }

    pub fn double(&mut self, field: u32, v: f64) -> &mut Self {
        if v.to_bits() != 0 {
            self.key(field, FIXED64);
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
        self
    }

    pub fn float(&mut self, field: u32, v: f32) -> &mut Self {
        if v.to_bits() != 0 {
            self.key(field, FIXED32);
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
        self
    }

    pub fn bytes(&mut self, field: u32, v: &[u8]) -> &mut Self {
        if !v.is_empty() {
            self.key(field, LEN);
            self.varint(v.len() as u64);
            self.buf.extend_from_slice(v);
        }
        self
    }

    /// A string that is always written, even when empty (descriptor names).
    pub fn string(&mut self, field: u32, v: &str) -> &mut Self {
        self.key(field, LEN);
        self.varint(v.len() as u64);
        self.buf.extend_from_slice(v.as_bytes());
        self
    }

    /// A sub-message (always written, so an empty message is still present).
    pub fn message(&mut self, field: u32, m: &Encoder) -> &mut Self {
        self.key(field, LEN);
        self.varint(m.buf.len() as u64);
        self.buf.extend_from_slice(&m.buf);
        self
    }

    /// `repeated double` packed.
    pub fn packed_doubles(&mut self, field: u32, v: &[f64]) -> &mut Self {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.bytes(field, &bytes)
    }
}

/// A `google.protobuf.Timestamp` for `t` seconds.
pub fn timestamp(t: f64) -> Encoder {
    let seconds = t.floor();
    let nanos = ((t - seconds) * 1e9).round().min(999_999_999.0);
    let mut e = Encoder::new();
    e.int(1, seconds as i64).int(2, nanos as i64);
    e
}

/// Building `FileDescriptorSet`s (descriptor.proto field numbers).
pub mod descriptor {
    use super::Encoder;

    /// Field types of `FieldDescriptorProto.Type`.
    #[derive(Clone, Copy)]
    pub enum Type {
        Double = 1,
        Float = 2,
        Int64 = 3,
        Uint64 = 4,
        Int32 = 5,
        Fixed32 = 7,
        String = 9,
        Message = 11,
        Bytes = 12,
        Uint32 = 13,
        Enum = 14,
    }

    /// One field: name, number, type, `.pkg.Type` for messages and enums, repeated or not.
    pub struct Field<'a> {
        pub name: &'a str,
        pub number: u32,
        pub ty: Type,
        pub type_name: Option<&'a str>,
        pub repeated: bool,
    }

    pub const fn field(name: &str, number: u32, ty: Type) -> Field<'_> {
        Field { name, number, ty, type_name: None, repeated: false }
    }

    pub const fn typed<'a>(name: &'a str, number: u32, ty: Type, type_name: &'a str) -> Field<'a> {
        Field { name, number, ty, type_name: Some(type_name), repeated: false }
    }

    pub fn message(name: &str, fields: &[Field], enums: &[Encoder]) -> Encoder {
        let mut m = Encoder::new();
        m.string(1, name);
        for f in fields {
            let mut fe = Encoder::new();
            fe.string(1, f.name);
            fe.uint(3, f.number as u64);
            fe.uint(4, if f.repeated { 3 } else { 1 });
            fe.uint(5, f.ty as u64);
            if let Some(t) = f.type_name {
                fe.string(6, t);
            }
            fe.string(10, &json_name(f.name));
            m.message(2, &fe);
        }
        for e in enums {
            m.message(4, e);
        }
        m
    }

    pub fn enumeration(name: &str, values: &[(&str, u32)]) -> Encoder {
        let mut e = Encoder::new();
        e.string(1, name);
        for (n, v) in values {
            let mut ve = Encoder::new();
            ve.string(1, n);
            // Written even when zero: the first value of a proto3 enum is 0.
            ve.buf.extend_from_slice(&[0x10]);
            let mut num = Encoder::new();
            num.varint(*v as u64);
            ve.buf.extend_from_slice(&num.buf);
            e.message(2, &ve);
        }
        e
    }

    pub fn file(name: &str, package: &str, dependencies: &[&str], messages: &[Encoder]) -> Encoder {
        let mut f = Encoder::new();
        f.string(1, name);
        f.string(2, package);
        for d in dependencies {
            f.string(3, d);
        }
        for m in messages {
            f.message(4, m);
        }
        f.string(12, "proto3");
        f
    }

    pub fn set(files: &[Encoder]) -> Vec<u8> {
        let mut s = Encoder::new();
        for f in files {
            s.message(1, f);
        }
        s.buf
    }

    fn json_name(name: &str) -> String {
        let mut out = String::new();
        let mut upper = false;
        for c in name.chars() {
            if c == '_' {
                upper = true;
            } else if upper {
                out.extend(c.to_uppercase());
                upper = false;
            } else {
                out.push(c);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_and_fields_encode_as_the_spec_examples() {
        // The protobuf docs' example: field 1 = 150 → 08 96 01.
        let mut e = Encoder::new();
        e.uint(1, 150);
        assert_eq!(e.buf, [0x08, 0x96, 0x01]);
        let mut s = Encoder::new();
        s.string(2, "testing");
        assert_eq!(s.buf, [0x12, 0x07, b't', b'e', b's', b't', b'i', b'n', b'g']);
        let ts = timestamp(1.25);
        assert_eq!(ts.buf, [0x08, 0x01, 0x10, 0x80, 0xe5, 0x9a, 0x77]);
    }
}
