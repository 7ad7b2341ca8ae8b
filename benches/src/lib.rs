//! Criterion benches of the emr-scanner cores (see `benches/`); this library is empty.
