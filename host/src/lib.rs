//! Host side of the emr-scanner.
