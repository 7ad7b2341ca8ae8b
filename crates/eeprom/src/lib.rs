//! Layout of the emr-scanner EEPROM.
#![cfg_attr(not(test), no_std)]
