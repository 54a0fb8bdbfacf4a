//! The out-of-core split: scan, plan, bucket, spill files and the manifest.
