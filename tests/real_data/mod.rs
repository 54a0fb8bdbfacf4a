//! Locating the shared real-data folder for the `#[ignore]`d tests that read
//! all of it (the small copies in tests/data are always tested).

use std::path::{Path, PathBuf};

/// The shared real-data root holding `sub`: `PATCHGRAPH_REAL_DATA`, or
/// `../shared/data/real` beside the repository. `None` (with a loud note on
/// stderr) when it is absent, e.g. on a CI machine without the shared folder.
pub fn shared_root(sub: &str) -> Option<PathBuf> {
    let found = std::env::var_os("PATCHGRAPH_REAL_DATA")
        .map(PathBuf::from)
        .into_iter()
        .chain([
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real"),
            PathBuf::from("/work/shared/data/real"),
        ])
        .find(|p| p.join(sub).is_dir());
    if found.is_none() {
        eprintln!(
            "SKIPPED: shared real data ({sub}/) not found; set PATCHGRAPH_REAL_DATA to run this test"
        );
    }
    found
}
