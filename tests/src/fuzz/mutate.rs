//! The mutators: generic byte-level ones, text ones (TOML values, OBJ tokens, numbers), and the
//! binary structures the readers parse (safetensors headers and data, EXR headers and offset
//! tables). All are driven by [`Rng`], so a mutation is a pure function of its stream.

use bcsdf::sampling::Rng;
use serde_json::Value;

/// Uniform index in `0..n` (n > 0).
pub fn pick(rng: &mut Rng, n: usize) -> usize {
    rng.below(n.max(1) as u64) as usize
}

pub fn choose<'a, T>(rng: &mut Rng, v: &'a [T]) -> &'a T {
    &v[pick(rng, v.len())]
}

/// Numbers as text that readers must handle: NaN, ±∞, overflow, subnormal, −0, huge integers.
pub const NUMBERS: [&str; 34] = [
    "nan", "NaN", "inf", "-inf", "+inf", "infinity", "1e308", "-1e308", "1e309", "1e-320", "-1e-320", "-0", "-0.0", "0",
    "0.0", "-1", "1", "2", "0.5", "-0.5", "1e6", "-1e6", "9223372036854775807", "-9223372036854775808",
    "18446744073709551615", "18446744073709551616", "4294967295", "4294967296", "2147483647", "2147483648",
    "2147483649", "1e-7", "3.14159", "65536",
];

/// f64 values for binary data and JSON numbers.
pub const F64S: [f64; 16] = [
    f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e308, -1e308, 1e-320, -0.0, 0.0, -1.0, 1.0, 1e38, -1e38, 3.4e38, 1e-45,
    0.5, 1e6,
];

/// Integers for sizes, counts, offsets and shapes.
pub const INTS: [i128; 20] = [
    0,
    1,
    -1,
    2,
    3,
    7,
    13,
    255,
    65535,
    65536,
    i32::MAX as i128,
    i32::MIN as i128,
    u32::MAX as i128,
    1 << 32,
    1 << 40,
    1 << 53,
    i64::MAX as i128,
    u64::MAX as i128 - 1,
    u64::MAX as i128,
    -(1 << 40),
];

/// One byte-level mutation of `b`, possibly using `other` (another seed) for splicing.
pub fn byte_mutation(rng: &mut Rng, b: &mut Vec<u8>, other: &[u8]) {
    let n = b.len();
    match pick(rng, 9) {
        0 if n > 0 => {
            // Flip a few bits.
            for _ in 0..1 + pick(rng, 4) {
                let i = pick(rng, n);
                b[i] ^= 1 << pick(rng, 8);
            }
        }
        1 => b.truncate(pick(rng, n + 1)),
        2 if n > 0 => {
            // Overwrite a byte with an interesting value.
            let i = pick(rng, n);
            b[i] = *choose(rng, &[0u8, 0xff, 0x7f, 0x80, b'\n', b'"', b'[', b'=', b'#', b'\\', b'/', b'-']);
        }
        3 => {
            // Splice: a prefix of `b` and a suffix of `other`.
            let cut = pick(rng, n + 1);
            let from = pick(rng, other.len() + 1);
            b.truncate(cut);
            b.extend_from_slice(&other[from..]);
        }
        4 if n > 0 => {
            // Duplicate a slice.
            let i = pick(rng, n);
            let len = (1 + pick(rng, 64)).min(n - i);
            let s = b[i..i + len].to_vec();
            let at = pick(rng, n + 1);
            b.splice(at..at, s);
        }
        5 if n > 0 => {
            // Delete a slice.
            let i = pick(rng, n);
            let len = (1 + pick(rng, 64)).min(n - i);
            b.drain(i..i + len);
        }
        6 if n >= 4 => {
            // An interesting 32-bit little-endian integer or float at a random offset.
            let i = pick(rng, n - 3);
            let v: [u8; 4] = if rng.uniform() < 0.5 {
                (*choose(rng, &INTS) as i64 as u32).to_le_bytes()
            } else {
                (*choose(rng, &F64S) as f32).to_le_bytes()
            };
            b[i..i + 4].copy_from_slice(&v);
        }
        7 if n >= 8 => {
            let i = pick(rng, n - 7);
            let v = (*choose(rng, &INTS) as i64 as u64).to_le_bytes();
            b[i..i + 8].copy_from_slice(&v);
        }
        _ => {
            // Random bytes inserted.
            let at = pick(rng, n + 1);
            let extra: Vec<u8> = (0..1 + pick(rng, 16)).map(|_| rng.next_u64() as u8).collect();
            b.splice(at..at, extra);
        }
    }
}

/// Byte ranges of the numeric tokens of `text` (digits with sign, dot, exponent).
fn number_spans(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut v = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit() || ((b[i] == b'-' || b[i] == b'+' || b[i] == b'.') && b.get(i + 1).is_some_and(|c| c.is_ascii_digit()));
        if starts && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_')) {
            let s = i;
            i += 1;
            while i < b.len() && (b[i].is_ascii_digit() || matches!(b[i], b'.' | b'e' | b'E' | b'_') || ((b[i] == b'-' || b[i] == b'+') && matches!(b[i - 1], b'e' | b'E'))) {
                i += 1;
            }
            v.push((s, i));
        } else {
            i += 1;
        }
    }
    v
}

/// Replaces one or a few numbers of `text` with [`NUMBERS`] entries.
pub fn replace_numbers(rng: &mut Rng, text: &str, extra: &[&str]) -> String {
    let spans = number_spans(text);
    if spans.is_empty() {
        return text.to_string();
    }
    let mut out = text.to_string();
    let k = 1 + pick(rng, 2);
    let mut chosen: Vec<(usize, usize)> = (0..k).map(|_| *choose(rng, &spans)).collect();
    chosen.sort();
    chosen.dedup();
    for &(s, e) in chosen.iter().rev() {
        let r = if !extra.is_empty() && rng.uniform() < 0.3 { choose(rng, extra).to_string() } else { choose(rng, &NUMBERS).to_string() };
        out.replace_range(s..e, &r);
    }
    out
}

/// Values a TOML key may be set to (beyond [`NUMBERS`]): strings, arrays, tables, booleans.
pub const TOML_VALUES: [&str; 20] = [
    "\"text\"", "''", "\"\"", "[1, 2, 3]", "[]", "[nan, 1, 2]", "[1e308, 1e308, 1e308]", "[0, 0, 0]", "[1, 2]",
    "[1, 2, 3, 4]", "[\"a\", \"b\", \"c\"]", "true", "false", "{}", "{ a = 1 }", "0x7fffffff", "1_000_000",
    "1979-05-27T07:32:00Z", "[[1, 2], [3]]", "\"red-fox\"",
];

/// One TOML-aware mutation of `text` (lines `key = value`), using `other` for swaps.
pub fn toml_mutation(rng: &mut Rng, text: &str, other: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let assigns: Vec<usize> = lines.iter().enumerate().filter(|(_, l)| l.contains('=') && !l.trim_start().starts_with('#')).map(|(i, _)| i).collect();
    let others: Vec<&str> = other.lines().filter(|l| l.contains('=')).collect();
    if assigns.is_empty() || lines.is_empty() {
        return replace_numbers(rng, text, &[]);
    }
    let i = *choose(rng, &assigns);
    let (key, value) = {
        let l = &lines[i];
        let eq = l.find('=').unwrap_or(0);
        (l[..eq].trim_end().to_string(), l[eq + 1..].trim().to_string())
    };
    match pick(rng, 10) {
        0..=2 => lines[i] = format!("{key} = {}", choose(rng, &NUMBERS)),
        3 => lines[i] = format!("{key} = {}", choose(rng, &TOML_VALUES)),
        4 => {
            // Replace one number inside the value (array elements, signs).
            lines[i] = format!("{key} = {}", replace_numbers(rng, &value, &[]));
        }
        5 if !others.is_empty() => {
            // Another line's value under this key, or another key with this value.
            let o = *choose(rng, &others);
            let eq = o.find('=').unwrap_or(0);
            if rng.uniform() < 0.5 {
                lines[i] = format!("{key} = {}", o[eq + 1..].trim());
            } else {
                lines[i] = format!("{} = {value}", o[..eq].trim());
            }
        }
        6 => {
            lines.remove(i);
        }
        7 => {
            let l = lines[i].clone();
            lines.insert(i, l);
        }
        8 => {
            let l = &lines[i];
            let cut = pick(rng, l.len() + 1);
            let cut = (0..=cut).rev().find(|&c| l.is_char_boundary(c)).unwrap_or(0);
            lines[i] = l[..cut].to_string();
        }
        _ => {
            // Move a table header or a line elsewhere.
            let j = pick(rng, lines.len());
            let l = lines.remove(i);
            lines.insert(j.min(lines.len()), l);
        }
    }
    let mut s = lines.join("\n");
    s.push('\n');
    s
}

/// A parsed safetensors file: header JSON and the data section.
#[derive(Debug)]
pub struct Safetensors {
    pub header: serde_json::Map<String, Value>,
    pub data: Vec<u8>,
}

impl Safetensors {
    pub fn parse(b: &[u8]) -> Option<Self> {
        let n = u64::from_le_bytes(b.get(..8)?.try_into().ok()?) as usize;
        let h = b.get(8..8usize.checked_add(n)?)?;
        let header = serde_json::from_slice::<serde_json::Map<String, Value>>(h).ok()?;
        Some(Self { header, data: b[8 + n..].to_vec() })
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let h = serde_json::to_vec(&self.header).expect("a JSON map serialises");
        let mut out = (h.len() as u64).to_le_bytes().to_vec();
        out.extend_from_slice(&h);
        out.extend_from_slice(&self.data);
        out
    }
}

fn json_int(rng: &mut Rng) -> Value {
    let v = *choose(rng, &INTS);
    if v >= 0 && v <= u64::MAX as i128 {
        Value::from(v as u64)
    } else {
        Value::from(v as i64)
    }
}

/// Strings a metadata value may be replaced with.
const META_VALUES: [&str; 14] = ["", "NaN", "-1", "0", "1e400", "2", "[]", "{}", "[1, 2]", "null", "\"x\"", "[[0, 1]]", "inf", "0.5"];

/// One structure-aware mutation of a safetensors file: a tensor's dtype, shape, offsets, name or
/// presence; the metadata; the header length field; or a value in the data section.
pub fn safetensors_mutation(rng: &mut Rng, bytes: &[u8]) -> Vec<u8> {
    let Some(mut st) = Safetensors::parse(bytes) else { return bytes.to_vec() };
    let names: Vec<String> = st.header.keys().filter(|k| *k != "__metadata__").cloned().collect();
    let op = pick(rng, 12);
    if names.is_empty() && op < 6 {
        return st.to_bytes();
    }
    let name = choose(rng, &names).clone();
    match op {
        0 => {
            let d = *choose(rng, &["F16", "BF16", "F64", "I8", "U8", "I16", "I32", "I64", "U64", "BOOL", "F8_E4M3", "F8_E5M2", "E8M0", "X", ""]);
            st.header[&name]["dtype"] = Value::from(d);
        }
        1 => {
            // Shape: a dimension changed, added, dropped, swapped; or a shape that is not an array.
            let t = &mut st.header[&name]["shape"];
            if let Some(a) = t.as_array_mut() {
                match pick(rng, 5) {
                    0 if !a.is_empty() => {
                        let i = pick(rng, a.len());
                        a[i] = json_int(rng);
                    }
                    1 => a.push(json_int(rng)),
                    2 if !a.is_empty() => {
                        a.pop();
                    }
                    3 => a.reverse(),
                    _ => {
                        for x in a.iter_mut() {
                            let v = x.as_u64().unwrap_or(1);
                            *x = Value::from(v.saturating_mul(2));
                        }
                    }
                }
            } else {
                *t = Value::from(vec![1]);
            }
        }
        2 => {
            // Offsets: beyond the file, reversed, overlapping, huge.
            let len = st.data.len() as u64;
            let o = &mut st.header[&name]["data_offsets"];
            let (a, b) = (o[0].as_u64().unwrap_or(0), o[1].as_u64().unwrap_or(0));
            let v = match pick(rng, 7) {
                0 => [a, len.saturating_mul(1000)],
                1 => [b, a],
                2 => [a.saturating_add(4), b.saturating_add(4)],
                3 => [u64::MAX - 1, u64::MAX],
                4 => [0, b],
                5 => [a, b.saturating_sub(4)],
                _ => [a, a.saturating_add(1 << 40)],
            };
            *o = Value::from(v.to_vec());
        }
        3 => {
            let t = st.header.remove(&name).expect("present");
            st.header.insert(format!("{name}x"), t);
        }
        4 => {
            st.header.remove(&name);
        }
        5 => {
            let t = st.header[&name].clone();
            st.header.insert("extra".into(), t);
        }
        6..=7 => {
            // Metadata: a value replaced, a key dropped, or the whole map broken.
            if let Some(Value::Object(m)) = st.header.get_mut("__metadata__") {
                let keys: Vec<String> = m.keys().cloned().collect();
                if !keys.is_empty() {
                    let k = choose(rng, &keys).clone();
                    match pick(rng, 3) {
                        0 => {
                            m.remove(&k);
                        }
                        1 => {
                            let s = m[&k].as_str().unwrap_or("").to_string();
                            m.insert(k, Value::from(replace_numbers(rng, &s, &[])));
                        }
                        _ => {
                            m.insert(k, Value::from(*choose(rng, &META_VALUES)));
                        }
                    }
                }
            } else {
                st.header.insert("__metadata__".into(), Value::from(1));
            }
        }
        8..=9 => {
            // A value in the data section: NaN, ±∞, huge, subnormal, −0.
            let n = st.data.len();
            if n >= 4 {
                for _ in 0..1 + pick(rng, 3) {
                    let i = pick(rng, n / 4) * 4;
                    st.data[i..i + 4].copy_from_slice(&(*choose(rng, &F64S) as f32).to_le_bytes());
                }
            }
        }
        10 => {
            // The declared header length.
            let mut b = st.to_bytes();
            let n = *choose(rng, &[u64::MAX, u64::MAX / 2, 1 << 40, 100_000_001, b.len() as u64, 0, 1]);
            let n = if rng.uniform() < 0.5 { n } else { (u64::from_le_bytes(b[..8].try_into().expect("8 bytes")) as i64 + pick(rng, 9) as i64 - 4) as u64 };
            b[..8].copy_from_slice(&n.to_le_bytes());
            return b;
        }
        _ => {
            // The data section grown or cut.
            if rng.uniform() < 0.5 {
                let k = pick(rng, st.data.len() + 1);
                st.data.truncate(k);
            } else {
                st.data.extend(std::iter::repeat_n(0u8, 4 * (1 + pick(rng, 8))));
            }
        }
    }
    st.to_bytes()
}

/// The attributes of an EXR header: (name, type, offset of the value, size).
pub fn exr_attributes(b: &[u8]) -> (Vec<(String, String, usize, usize)>, usize) {
    let mut v = Vec::new();
    let mut i = 8;
    let cstr = |i: &mut usize| -> Option<String> {
        let s = *i;
        while *i < b.len() && b[*i] != 0 {
            *i += 1;
        }
        let r = String::from_utf8_lossy(b.get(s..*i)?).into_owned();
        *i += 1;
        Some(r)
    };
    while i < b.len() {
        let Some(name) = cstr(&mut i) else { break };
        if name.is_empty() {
            break;
        }
        let Some(ty) = cstr(&mut i) else { break };
        let Some(sz) = b.get(i..i + 4) else { break };
        let size = i32::from_le_bytes(sz.try_into().expect("4 bytes")).max(0) as usize;
        i += 4;
        v.push((name, ty, i, size));
        i += size;
    }
    (v, i)
}

/// One structure-aware mutation of a single-part scanline EXR: a header attribute's value or
/// size (windows, channels, compression), or an entry of the offset table.
pub fn exr_mutation(rng: &mut Rng, bytes: &[u8]) -> Vec<u8> {
    let mut b = bytes.to_vec();
    let (attrs, end) = exr_attributes(&b);
    if attrs.is_empty() {
        return b;
    }
    match pick(rng, 5) {
        0..=1 => {
            // A box2i / int / float / chlist value: write an interesting i32 into it.
            let (_, ty, off, size) = choose(rng, &attrs).clone();
            let windows: Vec<&(String, String, usize, usize)> = attrs.iter().filter(|a| a.1 == "box2i").collect();
            let (off, size) = if !windows.is_empty() && rng.uniform() < 0.6 { let w = choose(rng, &windows); (w.2, w.3) } else { (off, size) };
            if size >= 4 && off + size <= b.len() {
                let i = off + 4 * pick(rng, size / 4);
                let v = if ty == "float" && rng.uniform() < 0.5 { (*choose(rng, &F64S) as f32).to_le_bytes() } else { (*choose(rng, &INTS) as i64 as i32).to_le_bytes() };
                b[i..i + 4].copy_from_slice(&v);
            }
        }
        2 => {
            // The size field of an attribute.
            let (_, _, off, _) = choose(rng, &attrs).clone();
            let v = (*choose(rng, &INTS) as i64 as i32).to_le_bytes();
            b[off - 4..off].copy_from_slice(&v);
        }
        3 => {
            // Compression (one byte) or line order.
            if let Some(a) = attrs.iter().find(|a| a.0 == if rng.uniform() < 0.7 { "compression" } else { "lineOrder" }) {
                if a.2 < b.len() {
                    b[a.2] = rng.next_u64() as u8;
                }
            }
        }
        _ => {
            // An offset-table entry (the u64s right after the header).
            let entries = (b.len().saturating_sub(end + 1)) / 8;
            if entries > 0 {
                let k = pick(rng, entries.min(64));
                let i = end + 1 + 8 * k;
                if i + 8 <= b.len() {
                    let v = *choose(rng, &INTS) as i64 as u64;
                    let v = if rng.uniform() < 0.3 { (b.len() as u64).wrapping_add(pick(rng, 9) as u64).wrapping_sub(4) } else { v };
                    b[i..i + 8].copy_from_slice(&v.to_le_bytes());
                }
            }
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_found_and_replaced() {
        assert_eq!(number_spans("a = [1.5, -2e3] x1 = 3"), vec![(5, 8), (10, 14), (21, 22)]);
        let mut rng = Rng::new(1);
        let s = replace_numbers(&mut rng, "v 1 2 3", &[]);
        assert_ne!(s, "v 1 2 3");
    }
}
