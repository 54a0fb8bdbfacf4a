//! The library's top-level error: one variant per stage, each wrapping that
//! stage's own typed error so a message can name the file and the offending
//! values. The binary turns these into one-line messages and exit codes.

use std::path::PathBuf;

/// Any error the library returns.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Read(#[from] crate::io::ReadError),
    #[error(transparent)]
    Write(#[from] crate::io::WriteError),
    #[error(transparent)]
    Tiling(#[from] crate::tiling::TilingError),
    #[error(transparent)]
    Patch(#[from] crate::patch::PatchError),
    #[error(transparent)]
    Mesh(#[from] crate::mesh::MeshError),
    #[error(transparent)]
    Synth(#[from] crate::synth::SynthError),
    #[error(transparent)]
    Tiled(#[from] crate::pipeline::tiled::TiledError),
    /// A plain OS error on a path outside the readers and writers (work
    /// directories, manifests).
    #[error("{path}: {source}")]
    Fs {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
