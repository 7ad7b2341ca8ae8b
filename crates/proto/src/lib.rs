//! Wire protocol of the emr-scanner module: COBS frames, CRC-16, typed messages.
#![cfg_attr(not(test), no_std)]
#![deny(unsafe_code)]
#![deny(missing_docs, rustdoc::broken_intra_doc_links)]

pub mod crc;
