//! KUKA RSI telegrams (Robot Sensor Interface, the ETHERNET object): the controller sends a `<Rob>`
//! telegram every cycle (4 ms in IPO_FAST mode, 12 ms otherwise) over UDP, and the sensor (this PC) answers
//! each with a `<Sen>` telegram that echoes its `IPOC` within the cycle.
//!
//! ```text
//! <Rob TYPE="KUKA">
//!  <RIst X="1200.5" Y="0.0" Z="1500.0" A="0.0" B="90.0" C="0.0"/>
//!  <AIPos A1="7.45" A2="-72.66" A3="95.1" A4="0.0" A5="60.0" A6="0.0"/>
//!  <ASPos A1="7.45" .../>
//!  <GearTorque A1="-210.4" A2="1893.0" .../>
//!  <Delay D="0"/>
//!  <IPOC>4208209</IPOC>
//! </Rob>
//! ```
//!
//! Which elements carry what is the cell's RSI configuration (its XML file): the torques are whatever
//! object the user wired to the ETHERNET object's inputs, so the element's name is configurable
//! ([`RsiTags`]). The parser reads the root's children (elements with attributes, or with text), skips
//! declarations, comments and anything deeper, and refuses telegrams over [`MAX_TELEGRAM`] bytes.

use crate::limits::shown;

/// The largest telegram read (a KRC4 telegram is a few hundred bytes; its UDP buffer 1024 to 4096).
pub const MAX_TELEGRAM: usize = 16 * 1024;

/// The names of the elements the cell's RSI configuration uses.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RsiTags {
    /// The torques' element (attributes A1..A6, N m): `GearTorque` by default.
    pub torque: String,
    /// The actual axis angles (deg): `AIPos`.
    pub axes: String,
    /// The `Type` of the reply's root: the ETHERNET object's `<SEND>` sensor type (`ImFree` in KUKA's
    /// examples).
    pub sensor_type: String,
}

impl Default for RsiTags {
    fn default() -> Self {
        Self {
            torque: "GearTorque".to_string(),
            axes: "AIPos".to_string(),
            sensor_type: "ImFree".to_string(),
        }
    }
}

/// One element of a telegram: its name, attributes and text.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Element {
    /// The tag name.
    pub name: String,
    /// The attributes in order.
    pub attributes: Vec<(String, String)>,
    /// The text inside it (trimmed).
    pub text: String,
}

impl Element {
    /// The attribute `name`.
    pub fn attribute(&self, name: &str) -> Option<&str> {
        self.attributes.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
    }
}

/// A parsed XML telegram: the root's name and attributes, and its children.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Telegram {
    /// The root element (its text is empty).
    pub root: Element,
    /// Its children in order.
    pub children: Vec<Element>,
}

impl Telegram {
    /// The first child named `name`.
    pub fn child(&self, name: &str) -> Option<&Element> {
        self.children.iter().find(|e| e.name == name)
    }

    /// The IPOC: the controller's interpolation clock, ms.
    pub fn ipoc(&self) -> Result<u64, String> {
        let e = self.child("IPOC").ok_or("no <IPOC> element")?;
        e.text.parse::<u64>().map_err(|_| format!("IPOC {} is not a whole number", shown(&e.text)))
    }

    /// Six numbers from the attributes `names` of the child `element`.
    pub fn six(&self, element: &str, names: [&str; 6]) -> Result<Option<[f64; 6]>, String> {
        let Some(e) = self.child(element) else { return Ok(None) };
        let mut out = [0.0; 6];
        for (v, name) in out.iter_mut().zip(names) {
            let text = e.attribute(name).ok_or_else(|| format!("<{element}> has no attribute {name}"))?;
            *v =
                text.trim().parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| {
                    format!("<{element} {name}=\"{}\"> is not a finite number", shown(text))
                })?;
        }
        Ok(Some(out))
    }
}

/// The axis attributes.
pub const AXES: [&str; 6] = ["A1", "A2", "A3", "A4", "A5", "A6"];
/// The Cartesian attributes.
pub const CARTESIAN: [&str; 6] = ["X", "Y", "Z", "A", "B", "C"];

/// What the PC takes from a controller's telegram (`RIst`, `ASPos` and `Delay` are checked and kept for
/// the link's report and a user's use; the robot's message carries the actual axes and the torques).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobTelegram {
    /// The interpolation clock, ms.
    pub ipoc: u64,
    /// The actual axis angles, deg.
    pub axes_deg: Option<[f64; 6]>,
    /// The set-point axis angles (`ASPos`), deg.
    pub setpoint_axes_deg: Option<[f64; 6]>,
    /// The torques, N m.
    pub torques_nm: Option<[f64; 6]>,
    /// The actual Cartesian pose (`RIst`: mm, deg).
    pub cartesian: Option<[f64; 6]>,
    /// The controller's count of late replies (`Delay D`).
    pub delay: Option<u64>,
}

/// Reads a controller's telegram.
pub fn parse_rob(bytes: &[u8], tags: &RsiTags) -> Result<RobTelegram, String> {
    let t = parse(bytes)?;
    if t.root.name != "Rob" {
        return Err(format!("the root is <{}>, not <Rob>", shown(&t.root.name)));
    }
    let delay = match t.child("Delay") {
        Some(e) => Some(
            e.attribute("D")
                .and_then(|d| d.trim().parse::<u64>().ok())
                .ok_or("<Delay> has no whole-number attribute D")?,
        ),
        None => None,
    };
    Ok(RobTelegram {
        ipoc: t.ipoc()?,
        axes_deg: t.six(&tags.axes, AXES)?,
        setpoint_axes_deg: t.six("ASPos", AXES)?,
        torques_nm: t.six(&tags.torque, AXES)?,
        cartesian: t.six("RIst", CARTESIAN)?,
        delay,
    })
}

/// A controller's telegram (what the emulated controller sends).
pub fn format_rob(t: &RobTelegram, tags: &RsiTags) -> String {
    let six = |name: &str, attrs: [&str; 6], v: &[f64; 6]| {
        let a: Vec<String> = attrs.iter().zip(v).map(|(n, v)| format!("{n}=\"{v:.4}\"")).collect();
        format!("<{name} {}/>", a.join(" "))
    };
    let mut out = String::from("<Rob TYPE=\"KUKA\">");
    if let Some(c) = &t.cartesian {
        out.push_str(&six("RIst", CARTESIAN, c));
    }
    if let Some(a) = &t.axes_deg {
        out.push_str(&six(&tags.axes, AXES, a));
    }
    if let Some(a) = &t.setpoint_axes_deg {
        out.push_str(&six("ASPos", AXES, a));
    }
    if let Some(q) = &t.torques_nm {
        out.push_str(&six(&tags.torque, AXES, q));
    }
    out.push_str(&format!("<Delay D=\"{}\"/><IPOC>{}</IPOC></Rob>", t.delay.unwrap_or(0), t.ipoc));
    out
}

/// The PC's reply: zero corrections, the IPOC echoed.
pub fn format_sen(sensor_type: &str, ipoc: u64) -> String {
    format!(
        "<Sen Type=\"{sensor_type}\"><EStr>millpose</EStr><RKorr X=\"0.0\" Y=\"0.0\" Z=\"0.0\" A=\"0.0\" B=\"0.0\" \
         C=\"0.0\"/><IPOC>{ipoc}</IPOC></Sen>"
    )
}

/// Reads a reply (what the emulated controller checks): its IPOC.
pub fn parse_sen(bytes: &[u8]) -> Result<u64, String> {
    let t = parse(bytes)?;
    if t.root.name != "Sen" {
        return Err(format!("the root is <{}>, not <Sen>", shown(&t.root.name)));
    }
    t.ipoc()
}

/// Parses a flat XML telegram.
pub fn parse(bytes: &[u8]) -> Result<Telegram, String> {
    if bytes.len() > MAX_TELEGRAM {
        return Err(format!("{} bytes, more than a telegram's {MAX_TELEGRAM}", bytes.len()));
    }
    let text = std::str::from_utf8(bytes).map_err(|_| "not UTF-8 text".to_string())?;
    let mut s = Scanner { s: text, at: 0 };
    let mut root: Option<Element> = None;
    let mut children: Vec<Element> = Vec::new();
    // The open elements below the root: their names; a child's text is collected while it is open.
    let mut open: Vec<String> = Vec::new();
    let mut text_of_child = String::new();
    let mut closed = false;
    loop {
        let chunk = s.until('<');
        if !open.is_empty() && open.len() == 1 {
            text_of_child.push_str(chunk);
        } else if !chunk.trim().is_empty() && (root.is_none() || closed) {
            return Err(format!("text {} outside the root element", shown(chunk.trim())));
        }
        if s.done() {
            break;
        }
        if s.eat("<?") {
            s.past("?>").ok_or("a declaration without `?>`")?;
            continue;
        }
        if s.eat("<!--") {
            s.past("-->").ok_or("a comment without `-->`")?;
            continue;
        }
        if s.eat("</") {
            let name = s.name();
            s.skip_space();
            if !s.eat(">") {
                return Err(format!("the end tag </{}> is not closed", shown(name)));
            }
            match open.pop() {
                Some(n) if n == name => {
                    if open.is_empty()
                        && let Some(child) = children.last_mut()
                    {
                        child.text = text_of_child.trim().to_string();
                        text_of_child.clear();
                    }
                }
                None if root.as_ref().is_some_and(|r| r.name == name) && !closed => closed = true,
                _ => return Err(format!("</{}> closes no open element", shown(name))),
            }
            continue;
        }
        s.eat("<");
        let (element, self_closing) = s.start_tag()?;
        if closed {
            return Err(format!("<{}> after the root element", shown(&element.name)));
        }
        if root.is_none() {
            if self_closing {
                return Err("the root element is empty".to_string());
            }
            root = Some(element);
            continue;
        }
        if open.len() >= 8 {
            return Err("elements nested deeper than 8".to_string());
        }
        if open.is_empty() {
            if children.len() >= 256 {
                return Err("more than 256 elements".to_string());
            }
            children.push(element.clone());
            text_of_child.clear();
        }
        if !self_closing {
            open.push(element.name);
        }
    }
    let root = root.ok_or("no root element")?;
    if !closed {
        return Err(format!("the root <{}> is not closed", shown(&root.name)));
    }
    Ok(Telegram { root, children })
}

struct Scanner<'a> {
    s: &'a str,
    at: usize,
}

impl<'a> Scanner<'a> {
    fn done(&self) -> bool {
        self.at >= self.s.len()
    }

    fn rest(&self) -> &'a str {
        &self.s[self.at..]
    }

    fn until(&mut self, c: char) -> &'a str {
        let rest = self.rest();
        let n = rest.find(c).unwrap_or(rest.len());
        self.at += n;
        &rest[..n]
    }

    fn eat(&mut self, prefix: &str) -> bool {
        if self.rest().starts_with(prefix) {
            self.at += prefix.len();
            true
        } else {
            false
        }
    }

    fn past(&mut self, end: &str) -> Option<()> {
        let n = self.rest().find(end)?;
        self.at += n + end.len();
        Some(())
    }

    fn skip_space(&mut self) {
        let rest = self.rest();
        self.at += rest.len() - rest.trim_start().len();
    }

    fn name(&mut self) -> &'a str {
        let rest = self.rest();
        let n = rest
            .find(|c: char| !(c.is_alphanumeric() || matches!(c, '_' | '-' | '.' | ':')))
            .unwrap_or(rest.len());
        self.at += n;
        &rest[..n]
    }

    fn start_tag(&mut self) -> Result<(Element, bool), String> {
        let name = self.name();
        if name.is_empty() {
            return Err(format!("a `<` not followed by a tag name at {}", shown(self.rest())));
        }
        let mut attributes = Vec::new();
        loop {
            self.skip_space();
            if self.eat("/>") {
                return Ok((Element { name: name.to_string(), attributes, text: String::new() }, true));
            }
            if self.eat(">") {
                return Ok((Element { name: name.to_string(), attributes, text: String::new() }, false));
            }
            let attribute = self.name();
            if attribute.is_empty() {
                return Err(format!("<{}>: expected an attribute at {}", shown(name), shown(self.rest())));
            }
            self.skip_space();
            if !self.eat("=") {
                return Err(format!("<{} {}>: the attribute has no `=`", shown(name), shown(attribute)));
            }
            self.skip_space();
            let quote = match self.rest().chars().next() {
                Some(q @ ('"' | '\'')) => q,
                _ => return Err(format!("<{} {}=>: the value is not quoted", shown(name), shown(attribute))),
            };
            self.at += 1;
            let value = self.until(quote);
            if !self.eat(&quote.to_string()) {
                return Err(format!(
                    "<{} {}>: the value's quote is not closed",
                    shown(name),
                    shown(attribute)
                ));
            }
            if attributes.len() >= 64 {
                return Err(format!("<{}> has more than 64 attributes", shown(name)));
            }
            attributes.push((attribute.to_string(), unescape(value)));
        }
    }
}

fn unescape(v: &str) -> String {
    if !v.contains('&') {
        return v.to_string();
    }
    v.replace("&quot;", "\"")
        .replace("&apos;", "'")
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&amp;", "&")
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const KRC4: &str = r#"<?xml version="1.0"?>
<Rob TYPE="KUKA">
 <RIst X="1200.5" Y="0.0" Z="1500.0" A="0.0" B="90.0" C="0.0"/>
 <!-- the cell's configuration -->
 <AIPos A1="7.45" A2="-72.66" A3="95.1" A4="0.0" A5="60.0" A6="0.0"/>
 <ASPos A1="7.45" A2="-72.66" A3="95.1" A4="0.0" A5="60.0" A6="0.0"/>
 <GearTorque A1="-210.4" A2="1893.0" A3="-512" A4="12.5" A5="40.25" A6="-3.0"/>
 <Delay D="2"/>
 <IPOC>4208209</IPOC>
</Rob>"#;

    #[test]
    fn reads_a_controllers_telegram_and_writes_one_it_reads_back() {
        let tags = RsiTags::default();
        let t = parse_rob(KRC4.as_bytes(), &tags).unwrap();
        assert_eq!(t.ipoc, 4_208_209);
        assert_eq!(t.axes_deg.unwrap(), [7.45, -72.66, 95.1, 0.0, 60.0, 0.0]);
        assert_eq!(t.setpoint_axes_deg, t.axes_deg);
        assert_eq!(t.torques_nm.unwrap(), [-210.4, 1893.0, -512.0, 12.5, 40.25, -3.0]);
        assert_eq!(t.cartesian.unwrap()[0], 1200.5);
        assert_eq!(t.delay, Some(2));
        assert_eq!(parse_rob(format_rob(&t, &tags).as_bytes(), &tags).unwrap(), t);
        assert_eq!(parse_sen(format_sen("ImFree", 4_208_209).as_bytes()).unwrap(), 4_208_209);
        // Another cell's torque element.
        let other = RsiTags { torque: "Torque".to_string(), ..RsiTags::default() };
        assert_eq!(parse_rob(KRC4.as_bytes(), &other).unwrap().torques_nm, None);
    }

    #[test]
    fn broken_telegrams_say_what_is_wrong() {
        let tags = RsiTags::default();
        for (text, expected) in [
            ("", "no root"),
            ("<Rob>", "not closed"),
            ("<Rob><IPOC>12</IPOC>", "not closed"),
            ("<Rob></Rob>", "no <IPOC>"),
            ("<Rob><IPOC>-4</IPOC></Rob>", "whole number"),
            ("<Rob><AIPos A1=\"1\"/><IPOC>1</IPOC></Rob>", "no attribute A2"),
            ("<Rob><AIPos A1=1/><IPOC>1</IPOC></Rob>", "not quoted"),
            ("<Rob><IPOC>1</IPOC></Sen>", "closes no open"),
            ("<Sen><IPOC>1</IPOC></Sen>", "not <Rob>"),
            ("<Rob><IPOC>1</IPOC></Rob><x/>", "after the root"),
            (
                "<Rob><AIPos A1=\"nan\" A2=\"1\" A3=\"1\" A4=\"1\" A5=\"1\" A6=\"1\"/><IPOC>1</IPOC></Rob>",
                "finite",
            ),
        ] {
            let e = parse_rob(text.as_bytes(), &tags).unwrap_err();
            assert!(e.contains(expected), "{text}: {e}");
        }
        assert!(parse(&vec![b' '; MAX_TELEGRAM + 1]).unwrap_err().contains("more than"));
        assert!(parse(&"<a>".repeat(12).into_bytes()).unwrap_err().contains("deeper"));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3000))]
        #[test]
        fn arbitrary_text_parses_or_fails_without_a_panic(text in "[<>/=\"a-zA-Z0-9 !?-]{0,120}") {
            let _ = parse_rob(text.as_bytes(), &RsiTags::default());
        }

        #[test]
        fn mutated_telegrams_parse_or_fail_without_a_panic(at in 0usize..400, byte in any::<u8>(), cut in 0usize..400) {
            let mut b = KRC4.as_bytes().to_vec();
            let i = at.min(b.len() - 1);
            b[i] = byte;
            b.truncate(cut.max(1).min(b.len()));
            let _ = parse_rob(&b, &RsiTags::default());
        }
    }
}
