//! The graph files of `graphs/files/`, compiled into the binary so that `dart sim`
//! and `dart run` work from any directory.
