//! Progress reporting. The library never prints: long stages report to a
//! [`Progress`] observer, and the binary turns that into bars or log lines.

/// Observer of long-running work. Implementations must be cheap to call from
/// many threads.
pub trait Progress: Sync {
    /// A stage starts; `total` is the number of work units if known.
    fn start(&self, _stage: &str, _total: Option<u64>) {}
    /// `n` more units of the current stage are done.
    fn advance(&self, _n: u64) {}
    /// The current stage is finished.
    fn finish(&self, _stage: &str) {}
}

/// Reports nothing.
pub struct Silent;

impl Progress for Silent {}
