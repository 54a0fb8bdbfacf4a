//! Stage orchestration: runs the library's stages in order, locally or as
//! cluster jobs.
