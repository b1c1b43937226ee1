//! The one error type of this crate.

use std::path::PathBuf;

use crate::spec::UnitId;

/// Everything that can go wrong in this crate. Each message is one line and names the file, unit or value at fault.
///
/// A unit whose runner fails is *not* an [`Error`]: it is recorded as failed and reported in the
/// [`Summary`](crate::Summary); errors are for the plan, the store and the caller's arguments.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file or folder could not be read, written or renamed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A JSON file (or one line of `plan.jsonl`, named `plan.jsonl:LINE`) does not parse as what it should hold.
    #[error("{file}: {message}")]
    Parse {
        /// The file, with `:LINE` for a line of a JSON-lines file.
        file: String,
        /// What the parser said.
        message: String,
    },
    /// A string that should be a unit id (32 lowercase hex digits) is not one.
    #[error("`{id}` is not a unit id: {reason}")]
    BadId {
        /// The string as given.
        id: String,
        /// Why it is not an id.
        reason: &'static str,
    },
    /// A spec is invalid in itself (empty kind, malformed sha256, ...).
    #[error("invalid spec: {0}")]
    BadSpec(String),
    /// A line of `plan.jsonl` records an id that is not the hash of its spec (the file was edited by hand).
    #[error("{file}: recorded id {recorded} is not the id of its spec ({computed})")]
    IdMismatch {
        /// `plan.jsonl:LINE`.
        file: String,
        /// The id written in the line.
        recorded: UnitId,
        /// The id of the spec written in the line.
        computed: UnitId,
    },
    /// A unit id that is not in the plan.
    #[error("unit {0} is not in the plan")]
    UnknownUnit(UnitId),
    /// A unit's input names a unit that is not in the plan.
    #[error("unit {unit}: input `{input}` names unit {missing}, which is not in the plan (add it first)")]
    UnknownInputUnit {
        /// The unit whose input is at fault.
        unit: UnitId,
        /// The input's name.
        input: String,
        /// The id that is not in the plan.
        missing: UnitId,
    },
    /// The units' inputs form a cycle through this unit.
    #[error("unit {0} depends on itself through its inputs (cycle)")]
    Cycle(UnitId),
    /// No runner is registered for a unit's kind.
    #[error("unit {unit}: unknown kind `{kind}` (registered: {known})")]
    UnknownKind {
        /// The unit.
        unit: UnitId,
        /// Its kind.
        kind: String,
        /// The registered kinds, comma-separated.
        known: String,
    },
    /// [`run_one`](crate::run_one) was asked for a unit whose input unit is not done.
    #[error("unit {unit}: input `{input}` (unit {needs}) is not done")]
    InputNotDone {
        /// The unit asked for.
        unit: UnitId,
        /// The input's name.
        input: String,
        /// The input unit that is not done.
        needs: UnitId,
    },
    /// A unit that should be done (to read its outputs) is not.
    #[error("unit {0} is not done")]
    NotDone(UnitId),
    /// An output file that a done unit does not have (asked for by a unit's input, or by
    /// [`Store::output`](crate::Store::output)).
    #[error("unit {unit} has no output file `{file}`{}", input.as_ref().map_or(String::new(), |i| format!(" (input `{i}`)")))]
    MissingOutput {
        /// The unit that should have the file.
        unit: UnitId,
        /// The file asked for.
        file: String,
        /// The input that asked for it, if it was an input.
        input: Option<String>,
    },
    /// An input file's content is not the one its spec names.
    #[error("input file {}: sha256 is {actual}, the spec expects {expected}", path.display())]
    InputHash {
        /// The file as resolved.
        path: PathBuf,
        /// The hash written in the spec.
        expected: String,
        /// The hash of the file's bytes.
        actual: String,
    },
    /// A number of jobs out of range.
    #[error("jobs must be between 1 and {max}, got {jobs}")]
    Jobs {
        /// What was asked for.
        jobs: usize,
        /// The largest allowed ([`MAX_JOBS`](crate::MAX_JOBS)).
        max: usize,
    },
    /// The thread pool could not be built.
    #[error("cannot start the thread pool: {0}")]
    Pool(String),
    /// An outside [`Launcher`](crate::Launcher) broke (it could not start, or lost its cluster); the message is
    /// its own.
    #[error("{0}")]
    Launcher(String),
    /// A stop was requested ([`edirl_core::interrupt`]); see [`run_all`](crate::run_all).
    #[error("interrupted")]
    Interrupted,
    /// [`Backend::ReportOnly`](crate::Backend::ReportOnly) was asked for units that are not done.
    #[error("report only: {missing} needed unit(s) not done (the first: {first}, a {kind} unit); nothing was run")]
    NotRun {
        /// How many of the needed units are not done.
        missing: usize,
        /// The first of them in plan order.
        first: UnitId,
        /// Its kind.
        kind: String,
    },
}

impl Error {
    /// An [`Error::Io`] for `path`.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }
}
