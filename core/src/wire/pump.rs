//! A device link on a thread of its own: it talks to the device at the device's pace and hands what it
//! received to the consumer through a bounded queue. A consumer that falls behind loses the newest messages
//! (counted as `dropped_behind`), never the link's timing; dropping the [`Pump`] stops the thread.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use crate::sources::LinkReport;

/// How long a link's blocking calls wait before they look at the stop flag.
pub const POLL: Duration = Duration::from_millis(50);

enum Event<T> {
    Item(T),
    End,
    Failed(String),
}

struct Shared {
    stop: AtomicBool,
    report: Mutex<LinkReport>,
    /// Times by name, summarised into the report's `times_ms` when it is read (not on every message).
    times: Mutex<std::collections::BTreeMap<&'static str, super::Latencies>>,
}

/// The link thread's side: deliver messages, count, note, and look whether to stop.
pub struct Link<T> {
    shared: Arc<Shared>,
    tx: SyncSender<Event<T>>,
}

impl<T> Link<T> {
    /// Hands `item` to the consumer; false when the consumer is gone or asked to stop (the link should
    /// end). A full queue drops `item` and counts it.
    pub fn deliver(&self, item: T) -> bool {
        match self.tx.try_send(Event::Item(item)) {
            Ok(()) => !self.stopped(),
            Err(TrySendError::Full(_)) => {
                self.count("dropped_behind", 1);
                !self.stopped()
            }
            Err(TrySendError::Disconnected(_)) => false,
        }
    }

    /// Whether the consumer asked the link to stop.
    pub fn stopped(&self) -> bool {
        self.shared.stop.load(Ordering::Relaxed)
    }

    /// Connects to `addr`, trying again every 0.1 s for `within_s` (or until asked to stop); the stream
    /// reads with [`POLL`] as its timeout.
    pub fn connect_tcp(&self, addr: std::net::SocketAddr, within_s: f64) -> Option<std::net::TcpStream> {
        let start = std::time::Instant::now();
        while !self.stopped() && start.elapsed().as_secs_f64() < within_s {
            if let Ok(stream) = std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(500)) {
                let _ = stream.set_nodelay(true);
                let _ = stream.set_read_timeout(Some(POLL));
                return Some(stream);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        None
    }

    /// Adds one time (s) to the times `name` (reported as `name_p50_ms` .. `name_max_ms`).
    pub fn time(&self, name: &'static str, seconds: f64) {
        self.shared
            .times
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .entry(name)
            .or_default()
            .add(seconds);
    }

    /// Adds `n` to the counter `name`.
    pub fn count(&self, name: &str, n: u64) {
        *self.report().counts.entry(name.to_string()).or_default() += n;
    }

    /// Sets the counter `name`.
    pub fn set(&self, name: &str, n: u64) {
        self.report().counts.insert(name.to_string(), n);
    }

    /// Adds a note (at most 20 are kept: a link that notes every message does not grow).
    pub fn note(&self, text: impl Into<String>) {
        let mut report = self.report();
        if report.notes.len() < 20 {
            report.notes.push(text.into());
        }
    }

    /// The report, to change several fields at once.
    pub fn report(&self) -> MutexGuard<'_, LinkReport> {
        self.shared.report.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// The consumer's side of a link.
pub struct Pump<T> {
    name: String,
    rx: Option<Receiver<Event<T>>>,
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
    done: bool,
}

impl<T: Send + 'static> Pump<T> {
    /// Starts `run` on a thread named after the source; it delivers through its [`Link`] and returns when
    /// the stream ends (`Ok`) or fails (`Err`, the reason). At most `capacity` messages wait for the
    /// consumer.
    pub fn spawn(
        name: &str,
        capacity: usize,
        run: impl FnOnce(&Link<T>) -> Result<(), String> + Send + 'static,
    ) -> crate::Result<Self> {
        let (tx, rx) = std::sync::mpsc::sync_channel(capacity.max(1));
        let report = LinkReport { source: name.to_string(), ..LinkReport::default() };
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            report: Mutex::new(report),
            times: Mutex::new(std::collections::BTreeMap::new()),
        });
        let link = Link { shared: shared.clone(), tx };
        let thread = std::thread::Builder::new()
            .name(format!("link {}", name.chars().take(20).collect::<String>()))
            .spawn(move || {
                // A link that panics fails its stream (it does not look like its end).
                let end = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(&link))) {
                    Ok(Ok(())) => Event::End,
                    Ok(Err(reason)) => Event::Failed(reason),
                    Err(_) => Event::Failed("the link's thread failed (a bug: please report it)".to_string()),
                };
                // The end waits for room: it is never dropped (unless the consumer is gone).
                let _ = link.tx.send(end);
            })
            .map_err(|e| crate::Error::source(name, format!("cannot start the link's thread: {e}")))?;
        Ok(Self { name: name.to_string(), rx: Some(rx), shared, thread: Some(thread), done: false })
    }

    /// The next message; `None` at the end of the stream; the link's failure as the source's error.
    pub fn next_message(&mut self) -> crate::Result<Option<T>> {
        let Some(rx) = self.rx.as_ref().filter(|_| !self.done) else { return Ok(None) };
        loop {
            match rx.recv_timeout(Duration::from_secs(1)) {
                Ok(Event::Item(item)) => return Ok(Some(item)),
                Ok(Event::End) => {
                    self.done = true;
                    return Ok(None);
                }
                Err(RecvTimeoutError::Disconnected) => {
                    self.done = true;
                    return Err(crate::Error::source(&self.name, "the link's thread ended without a word"));
                }
                Ok(Event::Failed(reason)) => {
                    self.done = true;
                    return Err(crate::Error::source(&self.name, reason));
                }
                Err(RecvTimeoutError::Timeout) => {}
            }
        }
    }

    /// What the link counted so far.
    pub fn report(&self) -> LinkReport {
        let mut report = self.shared.report.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone();
        for (name, times) in
            self.shared.times.lock().unwrap_or_else(std::sync::PoisonError::into_inner).iter()
        {
            times.report_into(name, &mut report.times_ms);
        }
        report
    }
}

impl<T> Drop for Pump<T> {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        // The receiver goes first: a link blocked on delivering its end is released, then waited for.
        drop(self.rx.take());
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pump_delivers_in_order_counts_what_it_drops_and_reports_its_end() {
        let mut pump = Pump::spawn("test:link", 4, |link| {
            for i in 0..3 {
                link.deliver(i);
            }
            link.count("telegrams", 3);
            link.note("done");
            Ok(())
        })
        .unwrap();
        assert_eq!(
            (pump.next_message().unwrap(), pump.next_message().unwrap(), pump.next_message().unwrap()),
            (Some(0), Some(1), Some(2))
        );
        assert_eq!(pump.next_message().unwrap(), None);
        assert_eq!(pump.next_message().unwrap(), None);
        let report = pump.report();
        assert_eq!((report.source.as_str(), report.counts["telegrams"]), ("test:link", 3));

        let mut full = Pump::spawn("test:full", 2, |link| {
            for i in 0..10 {
                link.deliver(i);
            }
            Err("the device hung up".to_string())
        })
        .unwrap();
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(full.next_message().unwrap(), Some(0));
        assert_eq!(full.next_message().unwrap(), Some(1));
        let e = full.next_message().unwrap_err().to_string();
        assert!(e.contains("test:full") && e.contains("hung up"), "{e}");
        assert_eq!(full.report().counts["dropped_behind"], 8);
    }

    #[test]
    fn dropping_the_pump_stops_its_link() {
        let pump: Pump<u32> = Pump::spawn("test:stop", 1, |link| {
            while !link.stopped() {
                std::thread::sleep(Duration::from_millis(5));
            }
            Ok(())
        })
        .unwrap();
        drop(pump);
    }
}
