//! The bands a faithful twin's figures meet against the real process's (issue 17's "done when").

use serde::{Deserialize, Serialize};

/// How a figure of a twin's recording is judged against the real one's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Band {
    /// The ratio to the reference lies in `[low, high]`.
    Ratio {
        /// Lowest ratio.
        low: f64,
        /// Highest ratio.
        high: f64,
    },
    /// The value itself is at most `max`.
    AtMost {
        /// The largest value.
        max: f64,
    },
    /// The value is within `within` of the reference.
    Difference {
        /// The largest difference.
        within: f64,
    },
    /// The value has the reference's sign where the reference is beyond `beyond` in size.
    SameSign {
        /// Below this size the reference's sign is not judged.
        beyond: f64,
    },
}

impl Band {
    /// Whether `value` meets the band against `reference` (`None`: not judged).
    pub fn inside(self, value: f64, reference: f64) -> Option<bool> {
        match self {
            Band::Ratio { low, high } => {
                (reference != 0.0).then(|| (low..=high).contains(&(value / reference)))
            }
            Band::AtMost { max } => Some(value <= max),
            Band::Difference { within } => Some((value - reference).abs() <= within + 1e-12),
            Band::SameSign { beyond } => (reference.abs() > beyond).then_some(value * reference > 0.0),
        }
    }

    /// The band in words.
    pub fn describe(self) -> String {
        match self {
            Band::Ratio { low, high } => format!("{low}-{high}x"),
            Band::AtMost { max } => format!("<= {max}"),
            Band::Difference { within } => format!("+-{within}"),
            Band::SameSign { beyond } => format!("same sign beyond +-{beyond}"),
        }
    }
}

/// The bands a faithful twin meets against the real process (issue 17's "done when").
pub fn bands() -> Vec<(&'static str, Band)> {
    let ratio = |low, high| Band::Ratio { low, high };
    vec![
        ("raw_et", ratio(0.6, 1.6)),
        ("raw_er", ratio(0.5, 2.0)),
        ("posetq_et", ratio(0.6, 1.6)),
        ("bias_share", Band::AtMost { max: 0.25 }),
        ("lag1_acf", Band::Difference { within: 0.15 }),
        ("offset_s", Band::Difference { within: 0.03 }),
        ("corr_ev", Band::SameSign { beyond: 0.2 }),
        ("jump_share", ratio(0.3, 3.0)),
        ("tq_std_1", ratio(0.5, 2.0)),
        ("tq_std_2", ratio(0.5, 2.0)),
        ("tq_std_3", ratio(0.5, 2.0)),
        ("tq_std_4", ratio(0.5, 2.0)),
        ("tq_std_5", ratio(0.5, 2.0)),
        ("tq_std_6", ratio(0.5, 2.0)),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_judge_as_the_issue_says() {
        assert_eq!(Band::Ratio { low: 0.6, high: 1.6 }.inside(1.0, 2.0), Some(false));
        assert_eq!(Band::Ratio { low: 0.6, high: 1.6 }.inside(1.5, 2.0), Some(true));
        assert_eq!(Band::Difference { within: 0.03 }.inside(-0.06, -0.09), Some(true));
        assert_eq!(Band::SameSign { beyond: 0.2 }.inside(0.1, 0.02), None);
        assert_eq!(Band::SameSign { beyond: 0.2 }.inside(0.12, -0.45), Some(false));
        assert_eq!(Band::SameSign { beyond: 0.2 }.inside(0.0, 0.45), Some(false));
        assert_eq!(Band::AtMost { max: 0.25 }.inside(0.88, 0.01), Some(false));
    }
}
