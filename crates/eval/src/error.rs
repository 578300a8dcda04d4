//! The one error type of the evaluation commands. Its kind says whose move it is — the
//! user's ([`EvalError::is_bad_input`]: fix a file or an argument) or nobody's (something
//! failed while running) — so that a caller takes its exit code from the error, not from
//! the call site.

use parallax_sim::SimError;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Something the user gave is wrong — a plan, scene, calibration, image, PFM, recording,
    /// results or output folder, an argument; the message says what and where.
    #[error("{0}")]
    Input(String),
    /// A file could not be written, or a folder created or cleared. (The inner errors are
    /// part of the message, not a `source`: printed as a chain they would be said twice.)
    #[error("{}: {error}", path.display())]
    Write { path: PathBuf, error: std::io::Error },
    /// A simulation or a stage of one failed; `context` says which (a run id, a file).
    #[error("{context}: {error}")]
    Sim { context: String, error: SimError },
    /// Something else failed while running: the worker pool, encoding an image.
    #[error("{0}")]
    Runtime(String),
}

impl EvalError {
    /// Whether the user can fix this in the input (exit code 2), rather than a failure while
    /// running (exit code 3). A run's error counts as input when it names a model or a setting.
    pub fn is_bad_input(&self) -> bool {
        match self {
            EvalError::Input(_) => true,
            EvalError::Sim { error, .. } => error.is_bad_input(),
            EvalError::Write { .. } | EvalError::Runtime(_) => false,
        }
    }

    /// For `map_err` on writing `path`.
    pub(crate) fn write(path: &Path) -> impl FnOnce(std::io::Error) -> EvalError + '_ {
        move |error| EvalError::Write { path: path.to_path_buf(), error }
    }

    /// For `map_err` on a simulation stage, in `context`.
    pub(crate) fn sim(context: impl std::fmt::Display) -> impl FnOnce(SimError) -> EvalError {
        move |error| EvalError::Sim { context: context.to_string(), error }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kind_says_whose_move_it_is() {
        assert!(EvalError::Input("plan.toml:3:1: unknown key".into()).is_bad_input());
        let write = EvalError::write(Path::new("/out/results.jsonl"))(std::io::Error::other("disk full"));
        assert!(!write.is_bad_input());
        assert_eq!(write.to_string(), "/out/results.jsonl: disk full");
        let setting = EvalError::sim("run 3")(SimError::Config("sweep.segmenter: no such model".into()));
        assert!(setting.is_bad_input());
        assert_eq!(setting.to_string(), "run 3: sweep.segmenter: no such model");
        assert!(!EvalError::sim("run 3")(SimError::Stopped("the detector stopped".into())).is_bad_input());
        assert!(!EvalError::Runtime("no worker threads".into()).is_bad_input());
    }
}
