//! Writing to stdout without panicking when the reader goes away (`millpose detect ... | head`).

use std::io::Write;

use anyhow::Result;

/// Writes `text` to stdout. A closed pipe ends the program quietly with success, as for other Unix tools.
pub fn stdout(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        Err(e) => Err(anyhow::Error::new(e).context("writing to stdout")),
    }
}

/// [`stdout`] with a newline.
pub fn line(text: &str) -> Result<()> {
    stdout(&format!("{text}\n"))
}
