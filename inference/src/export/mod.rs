//! A model written for other renderers, with its input normalisation and output decoding: a
//! self-contained C99 header, a GLSL 4.50 compute shader, or JSON of plain arrays (formats in
//! `docs/formats.md`, "Exported models").
//!
//! Invariant: every format computes what [`Mlp::forward`] computes from the same f32 constants
//! (the kernel's own, written in shortest round-trip form): the same clamps, input scales,
//! normalisation, layers, LeakyReLU slope, output clamps and decoding. Only the rounding of the
//! sums and of `exp` differs.

mod c;
mod clike;
mod glsl;
mod json;
mod network;

use crate::weights::WeightsError;
use crate::{Mlp, DEFAULT_MODEL_BYTES};
use network::Network;
use std::path::Path;
use thiserror::Error;

pub use json::FORMAT_NAME as JSON_FORMAT_NAME;

/// Version of all three export formats (written in each).
pub const EXPORT_VERSION: u32 = 1;

/// An export format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// A C99 header: `static const float` tables and `static inline void furlod_mlp_predict`.
    C,
    /// A GLSL 4.50 compute shader with the same `furlod_mlp_predict`.
    Glsl,
    /// JSON: the tables as plain arrays, the normalisation and decoding named.
    Json,
}

impl Format {
    pub const ALL: [Format; 3] = [Format::C, Format::Glsl, Format::Json];

    /// The name `--format` takes.
    pub fn name(self) -> &'static str {
        match self {
            Format::C => "c",
            Format::Glsl => "glsl",
            Format::Json => "json",
        }
    }

    /// The usual file extension (`comp` tells glslangValidator the shader stage).
    pub fn extension(self) -> &'static str {
        match self {
            Format::C => "h",
            Format::Glsl => "comp",
            Format::Json => "json",
        }
    }
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Format {
    type Err = ExportError;

    fn from_str(s: &str) -> Result<Self, ExportError> {
        Format::ALL.into_iter().find(|f| f.name() == s).ok_or_else(|| ExportError::UnknownFormat(s.to_string()))
    }
}

/// Why an export failed.
#[derive(Debug, Error)]
pub enum ExportError {
    #[error("unknown export format `{0}` (expected c, glsl or json)")]
    UnknownFormat(String),
    // `error`, not `source`: the message already holds it, so an error chain prints it once.
    #[error("cannot read weights file {path}: {error}")]
    Read { path: String, error: std::io::Error },
    #[error("cannot export {path}: {error}")]
    Weights { path: String, error: WeightsError },
    /// Names the output file (`bcsdf::io::write_atomic`'s messages do).
    #[error(transparent)]
    Write(#[from] std::io::Error),
}

/// The model as source text in `format`.
pub fn export(mlp: &Mlp, format: Format) -> String {
    let net = Network::of(mlp);
    match format {
        Format::C => c::header(&net),
        Format::Glsl => glsl::shader(&net),
        Format::Json => json::document(&net),
    }
}

/// Loads a weights file (`None`: the embedded default model), exports it and writes `out`
/// atomically. Returns the number of bytes written.
pub fn export_file(weights: Option<&Path>, format: Format, out: &Path) -> Result<usize, ExportError> {
    let (bytes, path) = match weights {
        Some(p) => (
            std::fs::read(p).map_err(|error| ExportError::Read { path: p.display().to_string(), error })?,
            p.display().to_string(),
        ),
        None => (DEFAULT_MODEL_BYTES.to_vec(), "the embedded default model".to_string()),
    };
    let mlp = Mlp::from_bytes(&bytes).map_err(|error| ExportError::Weights { path, error })?;
    let text = export(&mlp, format);
    bcsdf::io::write_atomic(out, text.as_bytes())?;
    Ok(text.len())
}
