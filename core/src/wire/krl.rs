//! KRL value texts, as KukaVarProxy answers a read: `12.5`, `TRUE`, `"text"`, or a structure such as
//! `{E6AXIS: A1 7.45, A2 -72.66, A3 95.1, A4 0.0, A5 60.0, A6 0.0, E1 0.0, E2 0.0, E3 0.0, E4 0.0, E5 0.0, E6 0.0}`
//! (the type name and its colon are optional; structures nest up to [`MAX_DEPTH`]).

use crate::limits::shown;

/// The deepest nesting of structures read.
pub const MAX_DEPTH: usize = 8;

/// A KRL value.
#[derive(Clone, Debug, PartialEq)]
pub enum KrlValue {
    /// A REAL or an INT.
    Number(f64),
    /// A BOOL.
    Bool(bool),
    /// A CHAR array in quotes, or an ENUM value (`#NAME`).
    Text(String),
    /// A structure: its type name where given, and its fields in order.
    Struct {
        /// `E6AXIS`, `E6POS`, ...
        type_name: Option<String>,
        /// The fields by name.
        fields: Vec<(String, KrlValue)>,
    },
}

impl KrlValue {
    /// The field `name` of a structure (case-insensitive, as KRL is).
    pub fn field(&self, name: &str) -> Option<&KrlValue> {
        match self {
            Self::Struct { fields, .. } => {
                fields.iter().find(|(n, _)| n.eq_ignore_ascii_case(name)).map(|(_, v)| v)
            }
            _ => None,
        }
    }

    /// The number, where the value is one.
    pub fn number(&self) -> Option<f64> {
        match self {
            Self::Number(v) => Some(*v),
            _ => None,
        }
    }
}

/// Parses a value text.
pub fn parse(text: &str) -> Result<KrlValue, String> {
    let mut p = Parser { s: text.as_bytes(), at: 0 };
    let value = p.value(0)?;
    p.space();
    if p.at != p.s.len() {
        return Err(format!("unexpected {} after the value", shown(&text[p.at..])));
    }
    Ok(value)
}

/// The axes A1..A6 of an axis structure (`E6AXIS`, `AXIS`, or an unnamed structure with those fields).
pub fn axes(value: &KrlValue) -> Result<[f64; 6], String> {
    let mut out = [0.0; 6];
    for (i, v) in out.iter_mut().enumerate() {
        let name = format!("A{}", i + 1);
        *v = value
            .field(&name)
            .ok_or_else(|| format!("no field {name} (expected an axis structure {{A1 .., A6 ..}})"))?
            .number()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("field {name} is not a finite number"))?;
    }
    Ok(out)
}

/// An axis structure's text, as the controller writes it (`{E6AXIS: A1 7.45, ..., E1 0.0, ...}`).
pub fn format_axes(type_name: &str, axes: &[f64; 6], external: usize) -> String {
    let mut fields: Vec<String> =
        axes.iter().enumerate().map(|(i, v)| format!("A{} {v:.6}", i + 1)).collect();
    fields.extend((1..=external).map(|i| format!("E{i} 0.0")));
    format!("{{{type_name}: {}}}", fields.join(", "))
}

struct Parser<'a> {
    s: &'a [u8],
    at: usize,
}

impl Parser<'_> {
    fn space(&mut self) {
        while self.s.get(self.at).is_some_and(u8::is_ascii_whitespace) {
            self.at += 1;
        }
    }

    fn peek(&self) -> Option<u8> {
        self.s.get(self.at).copied()
    }

    fn word(&mut self) -> String {
        let start = self.at;
        while self.peek().is_some_and(|c| c.is_ascii_alphanumeric() || matches!(c, b'_' | b'$' | b'#')) {
            self.at += 1;
        }
        String::from_utf8_lossy(&self.s[start..self.at]).into_owned()
    }

    fn value(&mut self, depth: usize) -> Result<KrlValue, String> {
        self.space();
        match self.peek() {
            None => Err("the value is empty".to_string()),
            Some(b'{') => self.structure(depth),
            Some(b'"') => {
                self.at += 1;
                let start = self.at;
                while self.peek().is_some_and(|c| c != b'"') {
                    self.at += 1;
                }
                if self.peek().is_none() {
                    return Err("a text without its closing quote".to_string());
                }
                let text = String::from_utf8_lossy(&self.s[start..self.at]).into_owned();
                self.at += 1;
                Ok(KrlValue::Text(text))
            }
            Some(b'#') => Ok(KrlValue::Text(self.word())),
            Some(c) if c.is_ascii_digit() || matches!(c, b'-' | b'+' | b'.') => {
                let start = self.at;
                while self
                    .peek()
                    .is_some_and(|c| c.is_ascii_alphanumeric() || matches!(c, b'-' | b'+' | b'.'))
                {
                    self.at += 1;
                }
                let text = String::from_utf8_lossy(&self.s[start..self.at]);
                text.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .map(KrlValue::Number)
                    .ok_or_else(|| format!("{} is not a number", shown(&text)))
            }
            Some(_) => match self.word().to_ascii_uppercase().as_str() {
                "TRUE" => Ok(KrlValue::Bool(true)),
                "FALSE" => Ok(KrlValue::Bool(false)),
                "" => Err(format!("unexpected {}", shown(&String::from_utf8_lossy(&self.s[self.at..])))),
                w => Err(format!("{} is not a KRL value", shown(w))),
            },
        }
    }

    fn structure(&mut self, depth: usize) -> Result<KrlValue, String> {
        if depth >= MAX_DEPTH {
            return Err(format!("structures nested deeper than {MAX_DEPTH}"));
        }
        self.at += 1;
        self.space();
        // `{TYPE: ...}`: a word followed by a colon is the type name.
        let save = self.at;
        let first = self.word();
        self.space();
        let type_name = if !first.is_empty() && self.peek() == Some(b':') {
            self.at += 1;
            Some(first)
        } else {
            self.at = save;
            None
        };
        let mut fields = Vec::new();
        loop {
            self.space();
            match self.peek() {
                Some(b'}') => {
                    self.at += 1;
                    return Ok(KrlValue::Struct { type_name, fields });
                }
                None => return Err("a structure without its closing brace".to_string()),
                Some(_) => {}
            }
            if !fields.is_empty() {
                if self.peek() != Some(b',') {
                    return Err("fields must be separated by commas".to_string());
                }
                self.at += 1;
                self.space();
            }
            let name = self.word();
            if name.is_empty() {
                return Err(format!(
                    "expected a field name at {}",
                    shown(&String::from_utf8_lossy(&self.s[self.at..]))
                ));
            }
            let value = self.value(depth + 1)?;
            fields.push((name, value));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn reads_the_controllers_structures_and_scalars() {
        let v = parse("{E6AXIS: A1 7.45, A2 -72.66, A3 95.1, A4 0.0, A5 6.0E+01, A6 -0.5, E1 0.0, E2 0.0}")
            .unwrap();
        assert_eq!(axes(&v).unwrap(), [7.45, -72.66, 95.1, 0.0, 60.0, -0.5]);
        assert!(matches!(&v, KrlValue::Struct { type_name: Some(t), .. } if t == "E6AXIS"));
        let pos =
            parse("{E6POS: X 1200.5, Y -3.2, Z 1500.0, A 0.0, B 90.0, C 0.0, S 6, T 27, E1 0.0}").unwrap();
        assert_eq!(pos.field("s").and_then(KrlValue::number), Some(6.0));
        assert_eq!(parse(" 12.5 ").unwrap(), KrlValue::Number(12.5));
        assert_eq!(parse("TRUE").unwrap(), KrlValue::Bool(true));
        assert_eq!(parse("\"a b\"").unwrap(), KrlValue::Text("a b".to_string()));
        assert_eq!(parse("#T1").unwrap(), KrlValue::Text("#T1".to_string()));
        let nested = parse("{FRAME: {A1 1}, X 2}").unwrap_err();
        assert!(nested.contains("field name"), "{nested}");
        let text = format_axes("E6AXIS", &[1.0, -2.0, 3.5, 0.0, 0.0, 0.25], 6);
        assert_eq!(axes(&parse(&text).unwrap()).unwrap(), [1.0, -2.0, 3.5, 0.0, 0.0, 0.25]);
    }

    #[test]
    fn bad_texts_say_what_is_wrong() {
        for (text, expected) in [
            ("", "empty"),
            ("{E6AXIS: A1 1.0, A2", "empty"),
            ("{A1 1.0 A2 2.0}", "commas"),
            ("{A1 1.0", "closing brace"),
            ("1.0.0", "not a number"),
            ("NaN", "not a KRL value"),
            ("{A1 1} x", "after the value"),
            ("\"open", "closing quote"),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(expected), "{text}: {e}");
        }
        assert!(axes(&parse("{A1 1, A2 2}").unwrap()).unwrap_err().contains("no field A3"));
        assert!(parse(&"{A ".repeat(20)).unwrap_err().contains("deeper"));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        #[test]
        fn any_text_parses_or_fails_without_a_panic(text in "\\PC{0,80}") {
            let _ = parse(&text);
        }

        #[test]
        fn mutated_structures_parse_or_fail_without_a_panic(cut in 0usize..90, byte in any::<u8>()) {
            let mut s = format_axes("E6AXIS", &[7.45, -72.66, 95.1, 0.0, 60.0, 0.0], 2).into_bytes();
            let at = cut.min(s.len() - 1);
            s[at] = byte;
            let _ = parse(&String::from_utf8_lossy(&s));
        }
    }
}
