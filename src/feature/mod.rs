//! Creases, corners and borders from the patch graph (paper §3.4, §3.5).
