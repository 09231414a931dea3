//! The tracker bridge emulator: a TCP server that streams the twin's tracker measurements as tracker CSV
//! rows (the header first) to every connected client, stamped with this host's clock when sent.

use std::io::Write;
use std::net::{TcpListener, TcpStream};
use std::sync::Mutex;
use std::sync::atomic::Ordering;
use std::time::Duration;

use serde::Serialize;

use millpose_core::sources::TrackerMeasurement;
use millpose_core::sources::tracker_csv::{HEADER, line};

use super::cell::Cell;

/// What the bridge counted.
#[derive(Debug, Default, Serialize)]
pub struct TrackerCounts {
    /// Connections accepted.
    pub connections: u64,
    /// Measurements taken from the twin.
    pub measurements: u64,
    /// Rows written (one per measurement and client).
    pub rows_sent: u64,
    /// Connections closed by a `disconnect@T` fault.
    pub disconnected: u64,
}

/// The bridge's clients.
#[derive(Default)]
pub struct Bridge {
    clients: Mutex<Vec<(TcpStream, u64)>>,
    counts: Mutex<TrackerCounts>,
}

impl Bridge {
    fn lock_counts(&self) -> std::sync::MutexGuard<'_, TrackerCounts> {
        self.counts.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Accepts clients until the cell stops.
    pub fn accept(&self, listener: TcpListener, cell: &Cell) {
        let _ = listener.set_nonblocking(true);
        while !cell.stopped() {
            match listener.accept() {
                Ok((mut stream, _)) => {
                    let _ = stream.set_nonblocking(false);
                    let _ = stream.set_write_timeout(Some(Duration::from_secs(1)));
                    if stream.write_all(format!("{HEADER}\n").as_bytes()).is_ok() {
                        self.lock_counts().connections += 1;
                        let generation = cell.generation.load(Ordering::SeqCst);
                        self.clients
                            .lock()
                            .unwrap_or_else(std::sync::PoisonError::into_inner)
                            .push((stream, generation));
                    }
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
        // The cell stopped: the listener closes first, so a client that sees the bridge close finds nothing
        // to reconnect to.
        drop(listener);
        self.clients.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clear();
    }

    /// Sends one measurement to every client (closing those of an older generation).
    pub fn send(&self, m: &TrackerMeasurement, cell: &Cell) {
        let row = format!("{}\n", line(m));
        let generation = cell.generation.load(Ordering::SeqCst);
        let mut clients = self.clients.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let before = clients.len();
        clients.retain(|(_, g)| *g == generation);
        let disconnected = (before - clients.len()) as u64;
        let mut sent = 0;
        clients.retain_mut(|(stream, _)| {
            let ok = stream.write_all(row.as_bytes()).is_ok();
            sent += u64::from(ok);
            ok
        });
        drop(clients);
        let mut counts = self.lock_counts();
        counts.measurements += 1;
        counts.rows_sent += sent;
        counts.disconnected += disconnected;
    }

    /// The counts.
    pub fn counts(&self) -> TrackerCounts {
        let c = self.lock_counts();
        TrackerCounts {
            connections: c.connections,
            measurements: c.measurements,
            rows_sent: c.rows_sent,
            disconnected: c.disconnected,
        }
    }
}
