//! The core's one error type: every variant says what was expected, what came, and where.

use std::path::PathBuf;

/// Result with the core's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the production core.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said (part of the message, not a separate cause: said once).
        error: std::io::Error,
    },

    /// A file is larger than anything of its kind can sensibly be (see [`crate::limits`]).
    #[error("{}: larger than {limit_bytes} bytes, the most this kind of file may have", path.display())]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// The limit.
        limit_bytes: u64,
    },

    /// A file is not a MATLAB v5 MAT-file, or it is damaged.
    #[error("{}: not a readable MATLAB v5 MAT-file: {reason}", path.display())]
    NotMatFile {
        /// The file.
        path: PathBuf,
        /// What was wrong with it.
        reason: String,
    },

    /// A MAT-file does not hold the variable the dataset layout names.
    #[error("{}: no variable named `{expected}` (it holds: {})", path.display(), crate::error::listed(holds))]
    MissingVariable {
        /// The file.
        path: PathBuf,
        /// The variable the layout expects.
        expected: String,
        /// The names of the variables the file holds.
        found: Vec<String>,
        /// What each of them is (`tau: a 100 x 6 double matrix`).
        holds: Vec<String>,
    },

    /// A matrix has the wrong shape or element type.
    #[error("{}: variable `{variable}` should be {expected}, found {actual}", path.display())]
    WrongShape {
        /// The file.
        path: PathBuf,
        /// The variable.
        variable: String,
        /// What the layout expects (for example "a real double N x 6 matrix").
        expected: String,
        /// What the file holds.
        actual: String,
    },

    /// A value that must be finite is NaN or infinite.
    #[error("{}: non-finite value {value} at row {row}, column {column} (1-based)", path.display())]
    NonFinite {
        /// The file (or the stream) the value came from.
        path: PathBuf,
        /// Row, 1-based as MATLAB and spreadsheets count.
        row: usize,
        /// Column, 1-based.
        column: usize,
        /// The value found.
        value: f64,
    },

    /// The three files of one process do not have the same number of rows.
    #[error(
        "{process}: row counts differ: {} has {lm_rows}, {} has {truth_rows}, {} has {torque_rows}",
        lm_path.display(), truth_path.display(), torque_path.display()
    )]
    RowCountMismatch {
        /// The process.
        process: String,
        /// The camera LM file.
        lm_path: PathBuf,
        /// Its rows.
        lm_rows: usize,
        /// The ground-truth file.
        truth_path: PathBuf,
        /// Its rows.
        truth_rows: usize,
        /// The torque file.
        torque_path: PathBuf,
        /// Its rows.
        torque_rows: usize,
    },

    /// Not enough rows for what was asked.
    #[error("too few rows for {what}: need at least {required}, have {actual}")]
    TooFewRows {
        /// What needed the rows (a split, a library, a window).
        what: String,
        /// Rows needed.
        required: usize,
        /// Rows available.
        actual: usize,
    },

    /// A process name that the dataset layout does not know.
    #[error("unknown process `{name}` (known: {})", known.join(", "))]
    UnknownProcess {
        /// The name given.
        name: String,
        /// The names the layout knows.
        known: Vec<String>,
    },

    /// A configuration value outside its valid range.
    #[error("invalid {field}: {reason}")]
    InvalidConfig {
        /// The field.
        field: String,
        /// Why it is invalid.
        reason: String,
    },

    /// A model file that cannot be used.
    #[error("{}: {reason}", path.display())]
    BadModelFile {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },

    /// A camera file that cannot be used.
    #[error("{}: {reason}", path.display())]
    BadCameraFile {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },

    /// A marker-target file that cannot be used.
    #[error("{}: {reason}", path.display())]
    BadTargetFile {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },

    /// An image that cannot be used.
    #[error("{}: {reason}", path.display())]
    BadImage {
        /// The file (or a description of the source).
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },

    /// A source of camera frames, robot states or tracker measurements that cannot be used.
    #[error("{name}: {reason}")]
    Source {
        /// The source as the user named it (its URI).
        name: String,
        /// What was wrong.
        reason: String,
    },

    /// A numerical method failed (for example a singular system that cannot be regularised).
    #[error("numerical failure in {what}: {reason}")]
    Numerical {
        /// The computation.
        what: String,
        /// What happened.
        reason: String,
    },
}

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, error: std::io::Error) -> Self {
        Self::Io { path: path.into(), error }
    }

    /// A source (named by its URI) that cannot be used.
    pub fn source(name: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Source { name: name.into(), reason: reason.into() }
    }

    /// An invalid configuration field.
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidConfig { field: field.into(), reason: reason.into() }
    }
}

/// Items of a list an error names: the first eight, then how many more.
pub(crate) fn listed(items: &[String]) -> String {
    const SHOWN: usize = 8;
    if items.is_empty() {
        return "nothing".to_string();
    }
    let mut out = items.iter().take(SHOWN).cloned().collect::<Vec<_>>().join(", ");
    if items.len() > SHOWN {
        out.push_str(&format!(" and {} more", items.len() - SHOWN));
    }
    out
}
