//! `serve --faults SPEC`: what goes wrong on the emulated cell's wire, drawn from the scenario's seed.
//!
//! SPEC is a comma-separated list: rates per RSI telegram `loss=P`, `late=P`, `duplicate=P`, `reorder=P`;
//! per camera frame `camera_drop=P`; events at a time of the run `malformed@T` (an extra telegram that is
//! no XML), `disconnect@T` (the KukaVarProxy and tracker servers drop their connections); `seed=N`.
//! Example: `loss=0.01,reorder=0.005,malformed@4,disconnect@8,camera_drop=0.02`.

use anyhow::{Result, bail};
use rand::RngExt;
use rand::rngs::ChaCha8Rng;

use millpose_core::random::Stream;

/// The faults to inject.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Faults {
    /// Telegrams not sent.
    pub loss: f64,
    /// Telegrams sent three cycles late.
    pub late: f64,
    /// Telegrams sent twice.
    pub duplicate: f64,
    /// Telegrams sent after the next one.
    pub reorder: f64,
    /// Frames not written.
    pub camera_drop: f64,
    /// Times of a malformed telegram, s.
    pub malformed_at: Vec<f64>,
    /// Times of a disconnect, s.
    pub disconnect_at: Vec<f64>,
    /// The seed (the scenario's unless given).
    pub seed: Option<u64>,
}

/// What happens to one telegram.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TelegramFault {
    /// Nothing.
    None,
    /// Not sent.
    Lost,
    /// Sent late.
    Late,
    /// Sent twice.
    Duplicated,
    /// Held back and sent after the next.
    Reordered,
}

impl Faults {
    /// Reads a SPEC.
    pub fn parse(spec: &str) -> Result<Self> {
        let mut f = Self::default();
        for item in spec.split(',').map(str::trim).filter(|i| !i.is_empty()) {
            if let Some((name, at)) = item.split_once('@') {
                let t: f64 = at
                    .parse()
                    .ok()
                    .filter(|t: &f64| t.is_finite() && *t >= 0.0)
                    .ok_or_else(|| anyhow::anyhow!("--faults {item}: `{at}` is not a time in seconds"))?;
                match name {
                    "malformed" => f.malformed_at.push(t),
                    "disconnect" => f.disconnect_at.push(t),
                    _ => bail!("--faults {item}: unknown event `{name}` (malformed@T, disconnect@T)"),
                }
                continue;
            }
            let Some((name, value)) = item.split_once('=') else {
                bail!("--faults {item}: expected NAME=VALUE or EVENT@T");
            };
            if name == "seed" {
                f.seed =
                    Some(value.parse().map_err(|_| anyhow::anyhow!("--faults {item}: not a whole number"))?);
                continue;
            }
            let p: f64 = value
                .parse()
                .ok()
                .filter(|p: &f64| (0.0..=0.5).contains(p))
                .ok_or_else(|| anyhow::anyhow!("--faults {item}: a rate is a number from 0 to 0.5"))?;
            match name {
                "loss" => f.loss = p,
                "late" => f.late = p,
                "duplicate" => f.duplicate = p,
                "reorder" => f.reorder = p,
                "camera_drop" => f.camera_drop = p,
                _ => bail!(
                    "--faults {item}: unknown fault `{name}` (loss, late, duplicate, reorder, camera_drop, seed, malformed@T, disconnect@T)"
                ),
            }
        }
        if f.loss + f.late + f.duplicate + f.reorder > 0.5 {
            bail!("--faults {spec}: the telegram faults add up to more than 0.5");
        }
        Ok(f)
    }

    /// The generator for the faults of one device (`device` keeps the devices' draws apart).
    pub fn rng(&self, scenario_seed: u64, device: u64) -> ChaCha8Rng {
        Stream::WireFaults.rng(self.seed.unwrap_or(scenario_seed).wrapping_add(device))
    }

    /// The next telegram's fault. After a fault the next two telegrams are clean, so that each injected
    /// fault shows up as exactly one count on the PC's side.
    pub fn telegram(&self, rng: &mut ChaCha8Rng, clean: &mut u32) -> TelegramFault {
        let u: f64 = rng.random();
        if *clean > 0 {
            *clean -= 1;
            return TelegramFault::None;
        }
        let mut edge = 0.0;
        for (p, fault) in [
            (self.loss, TelegramFault::Lost),
            (self.late, TelegramFault::Late),
            (self.duplicate, TelegramFault::Duplicated),
            (self.reorder, TelegramFault::Reordered),
        ] {
            edge += p;
            if u < edge {
                *clean = 2;
                return fault;
            }
        }
        TelegramFault::None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spec_is_read_and_bad_ones_say_why() {
        let f = Faults::parse("loss=0.01,reorder=0.02,malformed@4,disconnect@8.5,camera_drop=0.1,seed=3")
            .unwrap();
        assert_eq!((f.loss, f.reorder, f.camera_drop, f.seed), (0.01, 0.02, 0.1, Some(3)));
        assert_eq!((f.malformed_at.clone(), f.disconnect_at.clone()), (vec![4.0], vec![8.5]));
        for (spec, expected) in [
            ("loss=2", "0 to 0.5"),
            ("jitter=0.1", "unknown fault"),
            ("crash@3", "unknown event"),
            ("malformed@x", "not a time"),
            ("loss", "NAME=VALUE"),
            ("loss=0.3,late=0.3", "more than 0.5"),
        ] {
            let e = Faults::parse(spec).unwrap_err().to_string();
            assert!(e.contains(expected), "{spec}: {e}");
        }
        let mut rng = f.rng(1, 0);
        let mut clean = 0;
        let faults: Vec<TelegramFault> = (0..10_000).map(|_| f.telegram(&mut rng, &mut clean)).collect();
        let lost = faults.iter().filter(|x| **x == TelegramFault::Lost).count();
        assert!((60..=140).contains(&lost), "{lost}");
        assert!(faults.windows(2).all(|w| w[0] == TelegramFault::None || w[1] == TelegramFault::None));
    }
}
