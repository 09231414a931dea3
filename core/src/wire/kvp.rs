//! The KukaVarProxy protocol (TCP, port 7000 by default): the proxy running on the KRC4's Windows side
//! reads and writes KRL variables for a client.
//!
//! A message is `[id u16][length u16][body]`, big-endian, `length` the bytes of the body:
//! - a read request's body: `[mode u8 = 0][name length u16][name]`;
//! - a write request's body: `[mode u8 = 1][name length u16][name][value length u16][value]`;
//! - an answer's body: `[mode u8][value length u16][value][0x00][0x01][status u8]`, the value the variable's
//!   KRL text ([`super::krl`]), status 1 when the read or write succeeded, 0 when it failed (an unknown
//!   variable, for one).
//!
//! The id is the client's: the answer carries the request's, so pipelined requests are matched to their
//! answers. Messages are framed by their length ([`Framer`]), so a read of the socket may hold part of one
//! or several. Keep-alive ([`PING`]): a read of the name `PING`; any answer with its id shows the link is up
//! (this project's emulator answers `PONG`).

/// Read mode.
pub const MODE_READ: u8 = 0;
/// Write mode.
pub const MODE_WRITE: u8 = 1;
/// The keep-alive's variable name.
pub const PING: &str = "PING";
/// The largest message: the length field is 16 bits.
pub const MAX_MESSAGE: usize = 4 + u16::MAX as usize;

/// A request to the proxy.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Request {
    /// The client's message id.
    pub id: u16,
    /// The variable's name (`$AXIS_ACT`, `$TORQUE_AXIS_ACT[1]`).
    pub name: String,
    /// The value to write; `None` for a read.
    pub value: Option<String>,
}

/// The proxy's answer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Answer {
    /// The id of the request it answers.
    pub id: u16,
    /// The request's mode.
    pub mode: u8,
    /// The variable's value as KRL text.
    pub value: String,
    /// Whether the proxy could read (or write) the variable.
    pub ok: bool,
}

fn field(bytes: &[u8]) -> Result<[u8; 2], String> {
    u16::try_from(bytes.len())
        .map(u16::to_be_bytes)
        .map_err(|_| format!("{} bytes do not fit a 16-bit length", bytes.len()))
}

fn message(id: u16, body: &[u8]) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(4 + body.len());
    out.extend(id.to_be_bytes());
    out.extend(field(body)?);
    out.extend(body);
    Ok(out)
}

impl Request {
    /// A read of `name`.
    pub fn read(id: u16, name: &str) -> Self {
        Self { id, name: name.to_string(), value: None }
    }

    /// The request's bytes.
    pub fn encode(&self) -> Result<Vec<u8>, String> {
        let mut body = vec![if self.value.is_some() { MODE_WRITE } else { MODE_READ }];
        body.extend(field(self.name.as_bytes())?);
        body.extend(self.name.as_bytes());
        if let Some(value) = &self.value {
            body.extend(field(value.as_bytes())?);
            body.extend(value.as_bytes());
        }
        message(self.id, &body)
    }

    /// Reads a request from one whole message (as [`Framer`] splits them).
    pub fn decode(message: &[u8]) -> Result<Self, String> {
        let (id, body) = split(message)?;
        let (&mode, rest) = body.split_first().ok_or("a request without its mode byte")?;
        let (name, rest) = counted(rest, "the variable name")?;
        let name = text(name, "the variable name")?;
        if name.is_empty() {
            return Err("an empty variable name".to_string());
        }
        let value = match mode {
            MODE_READ if rest.is_empty() => None,
            MODE_READ => return Err(format!("{} bytes after a read request's name", rest.len())),
            MODE_WRITE => {
                let (value, rest) = counted(rest, "the value")?;
                if !rest.is_empty() {
                    return Err(format!("{} bytes after a write request's value", rest.len()));
                }
                Some(text(value, "the value")?)
            }
            m => return Err(format!("mode {m} is neither read (0) nor write (1)")),
        };
        Ok(Self { id, name, value })
    }
}

impl Answer {
    /// The answer's bytes.
    pub fn encode(&self) -> Result<Vec<u8>, String> {
        let mut body = vec![self.mode];
        body.extend(field(self.value.as_bytes())?);
        body.extend(self.value.as_bytes());
        body.extend([0, 1, u8::from(self.ok)]);
        message(self.id, &body)
    }

    /// Reads an answer from one whole message.
    pub fn decode(message: &[u8]) -> Result<Self, String> {
        let (id, body) = split(message)?;
        let (&mode, rest) = body.split_first().ok_or("an answer without its mode byte")?;
        let (value, tail) = counted(rest, "the value")?;
        let value = text(value, "the value")?;
        match tail {
            [0, 1, status] => Ok(Self { id, mode, value, ok: *status == 1 }),
            _ => Err(format!(
                "the answer ends in {} bytes {:02x?}, expected 00 01 and a status byte",
                tail.len(),
                &tail[..tail.len().min(8)]
            )),
        }
    }
}

fn split(message: &[u8]) -> Result<(u16, &[u8]), String> {
    let [a, b, c, d, body @ ..] = message else {
        return Err(format!("a message of {} bytes is shorter than its 4-byte header", message.len()));
    };
    let length = usize::from(u16::from_be_bytes([*c, *d]));
    if body.len() != length {
        return Err(format!("the header says {length} bytes follow, {} do", body.len()));
    }
    Ok((u16::from_be_bytes([*a, *b]), body))
}

fn counted<'a>(bytes: &'a [u8], what: &str) -> Result<(&'a [u8], &'a [u8]), String> {
    let [a, b, rest @ ..] = bytes else { return Err(format!("{what}'s length is missing")) };
    let n = usize::from(u16::from_be_bytes([*a, *b]));
    if rest.len() < n {
        return Err(format!("{what} is said to be {n} bytes, {} remain", rest.len()));
    }
    Ok(rest.split_at(n))
}

fn text(bytes: &[u8], what: &str) -> Result<String, String> {
    String::from_utf8(bytes.to_vec()).map_err(|_| format!("{what} is not UTF-8 text"))
}

/// Splits a byte stream into messages by their length fields.
#[derive(Debug, Default)]
pub struct Framer {
    buffer: Vec<u8>,
}

impl Framer {
    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buffer.extend_from_slice(bytes);
    }

    /// The next whole message, if one has arrived (at most [`MAX_MESSAGE`] bytes: the buffer holds at most
    /// one incomplete message beyond the whole ones).
    pub fn next_message(&mut self) -> Option<Vec<u8>> {
        let [_, _, c, d, ..] = self.buffer[..] else { return None };
        let total = 4 + usize::from(u16::from_be_bytes([c, d]));
        if self.buffer.len() < total {
            return None;
        }
        let rest = self.buffer.split_off(total);
        Some(std::mem::replace(&mut self.buffer, rest))
    }

    /// Bytes held that are not yet a whole message.
    pub fn pending(&self) -> usize {
        self.buffer.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn requests_and_answers_round_trip_and_frame_by_length() {
        let read = Request::read(7, "$AXIS_ACT");
        let bytes = read.encode().unwrap();
        assert_eq!(bytes[..7], [0, 7, 0, 12, 0, 0, 9]);
        assert_eq!(Request::decode(&bytes).unwrap(), read);
        let write = Request { id: 8, name: "$OV_PRO".to_string(), value: Some("50".to_string()) };
        assert_eq!(Request::decode(&write.encode().unwrap()).unwrap(), write);
        let answer = Answer { id: 7, mode: 0, value: "{E6AXIS: A1 1.0}".to_string(), ok: true };
        let a = answer.encode().unwrap();
        assert_eq!(a[a.len() - 3..], [0, 1, 1]);
        assert_eq!(Answer::decode(&a).unwrap(), answer);

        // Two answers and half of a third in one read, the rest in the next.
        let mut framer = Framer::default();
        let mut stream = a.clone();
        stream.extend(Answer { id: 9, ..answer.clone() }.encode().unwrap());
        stream.extend(&a[..5]);
        framer.push(&stream);
        assert_eq!(Answer::decode(&framer.next_message().unwrap()).unwrap().id, 7);
        assert_eq!(Answer::decode(&framer.next_message().unwrap()).unwrap().id, 9);
        assert_eq!(framer.next_message(), None);
        framer.push(&a[5..]);
        assert_eq!(Answer::decode(&framer.next_message().unwrap()).unwrap(), answer);
        assert_eq!(framer.pending(), 0);
    }

    #[test]
    fn broken_messages_say_what_is_wrong() {
        let a = Answer { id: 1, mode: 0, value: "1.0".to_string(), ok: false }.encode().unwrap();
        assert!(!Answer::decode(&a).unwrap().ok);
        let mut wrong_tail = a.clone();
        let n = wrong_tail.len();
        wrong_tail[n - 2] = 9;
        assert!(Answer::decode(&wrong_tail).unwrap_err().contains("00 01"));
        assert!(Answer::decode(&a[..3]).unwrap_err().contains("header"));
        assert!(Answer::decode(&a[..a.len() - 1]).unwrap_err().contains("follow"));
        let mut mode = Request::read(1, "X").encode().unwrap();
        mode[4] = 5;
        assert!(Request::decode(&mode).unwrap_err().contains("mode 5"));
        assert!(Request::read(1, &"x".repeat(70_000)).encode().unwrap_err().contains("16-bit"));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3000))]
        #[test]
        fn arbitrary_bytes_decode_or_fail_without_a_panic(bytes in proptest::collection::vec(any::<u8>(), 0..64)) {
            let _ = Request::decode(&bytes);
            let _ = Answer::decode(&bytes);
            let mut framer = Framer::default();
            framer.push(&bytes);
            while let Some(m) = framer.next_message() {
                prop_assert!(m.len() <= MAX_MESSAGE);
                let _ = Answer::decode(&m);
            }
        }

        #[test]
        fn mutated_answers_decode_or_fail_without_a_panic(at in 0usize..40, byte in any::<u8>()) {
            let mut a = Answer { id: 3, mode: 0, value: "{E6AXIS: A1 1.0, A2 2.0}".into(), ok: true }.encode().unwrap();
            let i = at.min(a.len() - 1);
            a[i] = byte;
            if let Ok(answer) = Answer::decode(&a) {
                let _ = super::super::krl::parse(&answer.value);
            }
        }
    }
}
