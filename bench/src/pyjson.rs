//! JSON values that keep their keys in order and their numbers as written
//! (an integer stays an integer, a float a float), printed as Python's
//! `json.dump(indent=N)` and `repr` print them.
//!
//! The reports of `scripts/bench.sh` and `scripts/soak.sh` were written by
//! Python; their readers (docs, earlier JSON files, diffs between runs) know
//! that layout. This module keeps it byte for byte, so moving the rules into
//! Rust changed no output: insertion-ordered objects, `", "`/`": "`
//! separators, ASCII-only strings (`\uXXXX`), floats as Python's shortest
//! `repr` (`1e-05`, `1.5e+16`, `200.0`).

use std::fmt::Write as _;

use serde::de::{Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};

/// A JSON value as Python's `json` module holds it.
#[derive(Debug, Clone, PartialEq)]
pub enum J {
    Null,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    List(Vec<J>),
    /// Keys in insertion order, as a Python `dict`.
    Obj(Vec<(String, J)>),
}

impl J {
    pub fn obj() -> Self {
        J::Obj(Vec::new())
    }

    /// `d[key]` (`None`: absent, or not an object).
    pub fn get(&self, key: &str) -> Option<&J> {
        match self {
            J::Obj(kv) => kv.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// `d[key] = value`: replaces in place, or appends (a `dict`'s order).
    pub fn set(&mut self, key: &str, value: impl Into<J>) {
        if let J::Obj(kv) = self {
            let value = value.into();
            match kv.iter_mut().find(|(k, _)| k == key) {
                Some(slot) => slot.1 = value,
                None => kv.push((key.to_string(), value)),
            }
        }
    }

    /// The number as a float (`None`: not a number).
    pub fn num(&self) -> Option<f64> {
        match *self {
            J::Int(i) => Some(i as f64),
            J::Float(f) => Some(f),
            _ => None,
        }
    }

    pub fn as_str(&self) -> Option<&str> {
        match self {
            J::Str(s) => Some(s),
            _ => None,
        }
    }

    /// Python's truth value (`if x:`).
    pub fn truthy(&self) -> bool {
        match self {
            J::Null => false,
            J::Bool(b) => *b,
            J::Int(i) => *i != 0,
            J::Float(f) => *f != 0.0,
            J::Str(s) => !s.is_empty(),
            J::List(v) => !v.is_empty(),
            J::Obj(kv) => !kv.is_empty(),
        }
    }

    /// `json.dumps(self, indent=indent)`.
    pub fn dump(&self, indent: usize) -> String {
        let mut out = String::new();
        self.write(&mut out, indent, 0);
        out
    }

    fn write(&self, out: &mut String, indent: usize, level: usize) {
        let pad = |out: &mut String, level: usize| {
            out.push('\n');
            out.push_str(&" ".repeat(indent * level));
        };
        match self {
            J::Null => out.push_str("null"),
            J::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
            J::Int(i) => {
                let _ = write!(out, "{i}");
            }
            J::Float(f) => out.push_str(&float_repr(*f)),
            J::Str(s) => write_str(out, s),
            J::List(v) if v.is_empty() => out.push_str("[]"),
            J::Obj(kv) if kv.is_empty() => out.push_str("{}"),
            J::List(v) => {
                out.push('[');
                for (i, x) in v.iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    pad(out, level + 1);
                    x.write(out, indent, level + 1);
                }
                pad(out, level);
                out.push(']');
            }
            J::Obj(kv) => {
                out.push('{');
                for (i, (k, x)) in kv.iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    pad(out, level + 1);
                    write_str(out, k);
                    out.push_str(": ");
                    x.write(out, indent, level + 1);
                }
                pad(out, level);
                out.push('}');
            }
        }
    }

    /// Python's `repr` of the value (`{'tick': 5, 'cause': 'x'}`), for the
    /// lines that printed a list or a dict as it is.
    pub fn repr(&self) -> String {
        match self {
            J::Null => "None".into(),
            J::Bool(b) => (if *b { "True" } else { "False" }).into(),
            J::Int(i) => i.to_string(),
            J::Float(f) => float_repr(*f),
            J::Str(s) => str_repr(s),
            J::List(v) => format!(
                "[{}]",
                v.iter().map(J::repr).collect::<Vec<_>>().join(", ")
            ),
            J::Obj(kv) => format!(
                "{{{}}}",
                kv.iter()
                    .map(|(k, v)| format!("{}: {}", str_repr(k), v.repr()))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }
    }
}

impl From<f64> for J {
    fn from(f: f64) -> Self {
        J::Float(f)
    }
}
impl From<i64> for J {
    fn from(i: i64) -> Self {
        J::Int(i)
    }
}
impl From<u64> for J {
    fn from(i: u64) -> Self {
        J::Int(i as i64)
    }
}
impl From<usize> for J {
    fn from(i: usize) -> Self {
        J::Int(i as i64)
    }
}
impl From<bool> for J {
    fn from(b: bool) -> Self {
        J::Bool(b)
    }
}
impl From<&str> for J {
    fn from(s: &str) -> Self {
        J::Str(s.to_string())
    }
}
impl From<String> for J {
    fn from(s: String) -> Self {
        J::Str(s)
    }
}
impl<T: Into<J>> From<Vec<T>> for J {
    fn from(v: Vec<T>) -> Self {
        J::List(v.into_iter().map(Into::into).collect())
    }
}

/// A string as `json.dumps` writes it (`ensure_ascii=True`).
fn write_str(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            '\u{8}' => out.push_str("\\b"),
            '\u{c}' => out.push_str("\\f"),
            c if (c as u32) < 0x20 || (c as u32) > 0x7e => {
                let mut buf = [0u16; 2];
                for u in c.encode_utf16(&mut buf) {
                    let _ = write!(out, "\\u{u:04x}");
                }
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

/// Python's `repr(str)` for the plain strings we print (single quotes unless
/// the text holds one).
fn str_repr(s: &str) -> String {
    let q = if s.contains('\'') && !s.contains('"') {
        '"'
    } else {
        '\''
    };
    let mut out = String::new();
    out.push(q);
    for c in s.chars() {
        match c {
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if c == q => {
                out.push('\\');
                out.push(c);
            }
            c if (c as u32) < 0x20 || c as u32 == 0x7f => {
                let _ = write!(out, "\\x{:02x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push(q);
    out
}

/// The shortest digits and the decimal exponent of `x` (`x = 0.d1d2… × 10^(e+1)`
/// as `d1.d2… × 10^e`), from Rust's shortest round-trip `{:e}`.
fn digits_exp(x: f64) -> (String, i32) {
    let s = format!("{:e}", x.abs());
    let (m, e) = s.split_once('e').expect("{:e} has an exponent");
    (m.replace('.', ""), e.parse().expect("an integer exponent"))
}

/// Python's `repr(float)`: the shortest round-trip digits, positional for
/// exponents -4..16, else `d.ddde±XX`.
pub fn float_repr(x: f64) -> String {
    if x.is_nan() {
        return "NaN".into();
    }
    if x.is_infinite() {
        return if x > 0.0 { "Infinity" } else { "-Infinity" }.into();
    }
    let sign = if x.is_sign_negative() { "-" } else { "" };
    if x == 0.0 {
        return format!("{sign}0.0");
    }
    let (d, e) = digits_exp(x);
    let body = if (-4..16).contains(&e) {
        if e < 0 {
            format!("0.{}{d}", "0".repeat((-e - 1) as usize))
        } else {
            let int_len = e as usize + 1;
            if d.len() <= int_len {
                format!("{d}{}.0", "0".repeat(int_len - d.len()))
            } else {
                format!("{}.{}", &d[..int_len], &d[int_len..])
            }
        }
    } else {
        let m = if d.len() > 1 {
            format!("{}.{}", &d[..1], &d[1..])
        } else {
            d
        };
        format!("{m}e{}{:02}", if e < 0 { '-' } else { '+' }, e.abs())
    };
    format!("{sign}{body}")
}

/// Python's `format(x, 'g')`: 6 significant digits, trailing zeros dropped,
/// scientific below 1e-4 and from 1e6.
pub fn fmt_g(x: f64) -> String {
    if !x.is_finite() {
        return if x.is_nan() {
            "nan".into()
        } else if x > 0.0 {
            "inf".into()
        } else {
            "-inf".into()
        };
    }
    if x == 0.0 {
        return if x.is_sign_negative() { "-0" } else { "0" }.into();
    }
    // The exponent after rounding to 6 significant digits.
    let sci = format!("{:.5e}", x);
    let (m, e) = sci.split_once('e').expect("{:e} has an exponent");
    let e: i32 = e.parse().expect("an integer exponent");
    let strip = |s: &str| -> String {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s.to_string()
        }
    };
    if (-4..6).contains(&e) {
        strip(&format!("{:.*}", (5 - e) as usize, x))
    } else {
        format!(
            "{}e{}{:02}",
            strip(m),
            if e < 0 { '-' } else { '+' },
            e.abs()
        )
    }
}

/// Python's `format(x, '.Ne')` (`1.234e-04`).
pub fn fmt_e(x: f64, digits: usize) -> String {
    if !x.is_finite() {
        return if x.is_nan() { "nan".into() } else { format!("{x}") };
    }
    let s = format!("{:.*e}", digits, x);
    let (m, e) = s.split_once('e').expect("{:e} has an exponent");
    let e: i32 = e.parse().expect("an integer exponent");
    format!("{m}e{}{:02}", if e < 0 { '-' } else { '+' }, e.abs())
}

/// Python's `round(x, digits)` of a float (correctly rounded, ties to even,
/// as Rust's fixed-precision formatting).
pub fn round(x: f64, digits: usize) -> f64 {
    if !x.is_finite() {
        return x;
    }
    format!("{:.*}", digits, x)
        .parse()
        .expect("a formatted float parses")
}

impl<'de> Deserialize<'de> for J {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = J;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON value")
            }
            fn visit_unit<E>(self) -> Result<J, E> {
                Ok(J::Null)
            }
            fn visit_none<E>(self) -> Result<J, E> {
                Ok(J::Null)
            }
            fn visit_bool<E>(self, b: bool) -> Result<J, E> {
                Ok(J::Bool(b))
            }
            fn visit_i64<E>(self, i: i64) -> Result<J, E> {
                Ok(J::Int(i))
            }
            fn visit_u64<E: serde::de::Error>(self, u: u64) -> Result<J, E> {
                i64::try_from(u)
                    .map(J::Int)
                    .map_err(|_| E::custom(format!("integer {u} out of range")))
            }
            fn visit_f64<E>(self, f: f64) -> Result<J, E> {
                Ok(J::Float(f))
            }
            fn visit_str<E>(self, s: &str) -> Result<J, E> {
                Ok(J::Str(s.to_string()))
            }
            fn visit_string<E>(self, s: String) -> Result<J, E> {
                Ok(J::Str(s))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<J, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = a.next_element()? {
                    v.push(x);
                }
                Ok(J::List(v))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut a: A) -> Result<J, A::Error> {
                let mut kv: Vec<(String, J)> = Vec::new();
                while let Some((k, v)) = a.next_entry::<String, J>()? {
                    // A repeated key keeps its first place and its last value, as a dict.
                    match kv.iter_mut().find(|(x, _)| *x == k) {
                        Some(slot) => slot.1 = v,
                        None => kv.push((k, v)),
                    }
                }
                Ok(J::Obj(kv))
            }
        }
        d.deserialize_any(V)
    }
}

/// Parses one JSON text into a [`J`].
pub fn parse(s: &str) -> Result<J, serde_json::Error> {
    serde_json::from_str(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    // Each expected text is what CPython 3 prints for the same value.
    #[test]
    fn floats_print_as_python_repr() {
        for (x, want) in [
            (1e-5, "1e-05"),
            (1.5e16, "1.5e+16"),
            (123456789.0, "123456789.0"),
            (0.1 + 0.2, "0.30000000000000004"),
            (200.0, "200.0"),
            (-0.0, "-0.0"),
            (0.00012, "0.00012"),
            (1e16, "1e+16"),
            (9999999999999998.0, "9999999999999998.0"),
            (-2.5e-7, "-2.5e-07"),
            (1.234, "1.234"),
        ] {
            assert_eq!(float_repr(x), want, "{x}");
        }
    }

    #[test]
    fn g_and_e_formats_are_python_s() {
        for (x, want) in [
            (5.0, "5"),
            (12.34, "12.34"),
            (123456789.0, "1.23457e+08"),
            (0.0001, "0.0001"),
            (0.00001234, "1.234e-05"),
            (999999.5, "1e+06"),
            (3.14159265, "3.14159"),
        ] {
            assert_eq!(fmt_g(x), want, "{x}");
        }
        assert_eq!(fmt_e(1.234e-4, 3), "1.234e-04");
        assert_eq!(fmt_e(5.0e12, 3), "5.000e+12");
        assert_eq!(round(2.675, 2), 2.67);
        assert_eq!(round(0.125, 2), 0.12);
    }

    #[test]
    fn dump_keeps_order_types_and_python_layout() {
        let v = parse(r#"{"b": 1, "a": [1.0, 2, "µs"], "e": {}, "l": [], "n": null}"#).unwrap();
        assert_eq!(
            v.dump(2),
            "{\n  \"b\": 1,\n  \"a\": [\n    1.0,\n    2,\n    \"\\u00b5s\"\n  ],\n  \"e\": {},\n  \"l\": [],\n  \"n\": null\n}"
        );
        assert_eq!(v.get("a").unwrap().repr(), "[1.0, 2, 'µs']");
        assert_eq!(
            parse(r#"[{"tick": 5, "cause": "it's"}]"#).unwrap().repr(),
            "[{'tick': 5, 'cause': \"it's\"}]"
        );
    }
}
