//! PLY header parsing (through ply-rs) into a small owned description with byte layouts, and
//! the size checks that run before anything is allocated from a header's counts.

use std::io::Cursor;
use std::path::Path;

use ply_rs::parser::Parser;
use ply_rs::ply::{DefaultElement, Encoding, PropertyType, ScalarType as PlyScalar};

use crate::formats::FormatError;

#[derive(Debug, Clone)]
pub struct Property {
    pub name: String,
    /// `None` for list properties.
    pub scalar: Option<ScalarType>,
}

#[derive(Debug, Clone)]
pub struct Element {
    pub name: String,
    pub count: usize,
    pub properties: Vec<Property>,
}

impl Element {
    /// Bytes per row in a binary file, `None` when a list property makes rows variable.
    pub fn row_size(&self) -> Option<usize> {
        self.properties.iter().map(|p| p.scalar.map(scalar_size)).sum()
    }

    pub fn has_property(&self, name: &str) -> bool {
        self.properties.iter().any(|p| p.name == name)
    }
}

#[derive(Debug, Clone)]
pub struct Header {
    pub encoding: Encoding,
    pub comments: Vec<String>,
    pub elements: Vec<Element>,
    /// Offset of the first byte after `end_header\n`.
    pub body_offset: usize,
    /// ply-rs's own header, for the general-case payload reader.
    pub raw: ply_rs::ply::Header,
}

/// PLY scalar types (ply-rs's enum is not `Copy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScalarType {
    Char,
    UChar,
    Short,
    UShort,
    Int,
    UInt,
    Float,
    Double,
}

impl From<&PlyScalar> for ScalarType {
    fn from(t: &PlyScalar) -> Self {
        match t {
            PlyScalar::Char => ScalarType::Char,
            PlyScalar::UChar => ScalarType::UChar,
            PlyScalar::Short => ScalarType::Short,
            PlyScalar::UShort => ScalarType::UShort,
            PlyScalar::Int => ScalarType::Int,
            PlyScalar::UInt => ScalarType::UInt,
            PlyScalar::Float => ScalarType::Float,
            PlyScalar::Double => ScalarType::Double,
        }
    }
}

pub fn scalar_size(t: ScalarType) -> usize {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// Parses the header at the start of `bytes`.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Header, FormatError> {
    if !bytes.contains_subslice(b"end_header") {
        return Err(FormatError::invalid(path, "header", "no `end_header` line (truncated or not a PLY file)"));
    }
    let mut cursor = Cursor::new(bytes);
    let parser = Parser::<DefaultElement>::new();
    let raw = parser
        .read_header(&mut cursor)
        .map_err(|e| FormatError::invalid(path, "header", e.to_string().replace('\n', " ").replace('\t', "")))?;
    let body_offset = cursor.position() as usize;
    let elements = raw
        .elements
        .values()
        .map(|e| Element {
            name: e.name.clone(),
            count: e.count,
            properties: e
                .properties
                .values()
                .map(|p| Property {
                    name: p.name.clone(),
                    scalar: match &p.data_type {
                        PropertyType::Scalar(s) => Some(ScalarType::from(s)),
                        PropertyType::List(..) => None,
                    },
                })
                .collect(),
        })
        .collect();
    let comments = raw.comments.clone();
    Ok(Header { encoding: raw.encoding, comments, elements, body_offset, raw })
}

impl Header {
    pub fn element(&self, name: &str) -> Option<&Element> {
        self.elements.iter().find(|e| e.name == name)
    }

    /// For binary files with fixed-size rows before `target`: the byte offset of `target`'s rows.
    /// Checks every claimed size against the file length. `None` when a list property comes
    /// first (the general reader handles those).
    pub fn binary_offset_of(&self, path: &Path, target: &str, file_len: usize) -> Result<Option<usize>, FormatError> {
        let mut offset = self.body_offset;
        for e in &self.elements {
            let Some(row) = e.row_size() else { return Ok(None) };
            let bytes = e.count.checked_mul(row).and_then(|b| b.checked_add(offset));
            let end = match bytes {
                Some(end) if end <= file_len => end,
                _ => {
                    return Err(FormatError::invalid(
                        path,
                        format!("element `{}`", e.name),
                        format!(
                            "header claims {} rows of {} bytes but only {} bytes follow the header (truncated file or bad count)",
                            e.count,
                            row,
                            file_len.saturating_sub(offset)
                        ),
                    ))
                }
            };
            if e.name == target {
                return Ok(Some(offset));
            }
            offset = end;
        }
        Ok(None)
    }

    /// Where the declared elements of a binary file end, when every element has fixed-size
    /// rows (the end of a list-bearing file is only known after reading it).
    pub fn binary_end(&self) -> Option<usize> {
        if matches!(self.encoding, Encoding::Ascii) {
            return None;
        }
        self.elements.iter().try_fold(self.body_offset, |at, e| e.count.checked_mul(e.row_size()?)?.checked_add(at))
    }

    /// For ASCII (or list-bearing) files: every value takes at least one character and one
    /// separator, so counts claiming more than that are rejected before reading.
    pub fn check_min_sizes(&self, path: &Path, file_len: usize) -> Result<(), FormatError> {
        let available = file_len.saturating_sub(self.body_offset);
        let mut needed: usize = 0;
        for e in &self.elements {
            let min_row = match self.encoding {
                Encoding::Ascii => 2 * e.properties.len().max(1),
                _ => e.properties.iter().map(|p| p.scalar.map(scalar_size).unwrap_or(1)).sum::<usize>(),
            };
            needed = e.count.checked_mul(min_row).and_then(|b| b.checked_add(needed)).unwrap_or(usize::MAX);
            if needed > available {
                return Err(FormatError::invalid(
                    path,
                    format!("element `{}`", e.name),
                    format!(
                        "header claims {} rows but only {} bytes follow the header (truncated file or bad count)",
                        e.count, available
                    ),
                ));
            }
        }
        Ok(())
    }
}

trait ContainsSubslice {
    fn contains_subslice(&self, needle: &[u8]) -> bool;
}

impl ContainsSubslice for [u8] {
    fn contains_subslice(&self, needle: &[u8]) -> bool {
        // The header is short; only look at its plausible extent.
        let hay = &self[..self.len().min(1 << 20)];
        hay.windows(needle.len()).any(|w| w == needle)
    }
}
