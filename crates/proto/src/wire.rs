//! Little-endian field readers and writers shared by the message codecs (protocol §2.4), and
//! [`wire_enum!`], which declares each wire enum once.

use crate::ErrorReply;

/// Declares a wire enum once: each value with its byte and its English name.
///
/// - `open`: one byte that may hold any value, so that a byte this version does not know
///   survives (a newer module can talk to an older host): a `Copy` newtype over the byte with
///   a named constant per known value, usable in patterns (`ErrorCode::Busy`); [`is_known`]
///   tells the two apart and `Unknown(byte)` builds any value. One byte, not an enum with an
///   `Unknown(u8)` variant (two bytes): every `Result` with an error reply in the firmware
///   carries one (310 B less flash on the ATmega328P, measured).
/// - `closed`: a byte outside the list is refused: `from_byte` returns `None` (a request's
///   argument, which the module checks).
///
/// [`is_known`]: crate::ErrorCode::is_known
macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        open $name:ident {
            $($(#[$vmeta:meta])* $variant:ident = $value:literal => $text:literal,)*
        }
    ) => {
        $(#[$meta])*
        #[repr(transparent)]
        #[derive(Clone, Copy, PartialEq, Eq, Hash)]
        pub struct $name(u8);

        #[allow(non_upper_case_globals)] // Reason: the values read like the variants they are.
        impl $name {
            $($(#[$vmeta])* pub const $variant: Self = Self($value);)*

            /// The value of a byte this version does not know (any byte: a known one gives
            /// its named value).
            #[allow(non_snake_case)] // Reason: reads as the unknown case of the enum.
            #[must_use]
            pub const fn Unknown(byte: u8) -> Self {
                Self(byte)
            }

            /// The byte on the wire.
            #[must_use]
            pub const fn to_byte(self) -> u8 {
                self.0
            }

            /// The value a byte names (an unknown one survives, see [`Self::is_known`]).
            #[must_use]
            pub const fn from_byte(byte: u8) -> Self {
                Self(byte)
            }

            /// Whether this version knows the value.
            #[must_use]
            pub const fn is_known(self) -> bool {
                self.variant_name().is_some()
            }

            /// A short English name, for logs and the CLI (`"unknown"` for a value this
            /// version does not know).
            #[must_use]
            pub const fn name(self) -> &'static str {
                match self.0 {
                    $($value => $text,)*
                    _ => "unknown",
                }
            }

            /// The name of the known value in code (`"Busy"`), for `Debug`.
            const fn variant_name(self) -> Option<&'static str> {
                match self.0 {
                    $($value => Some(stringify!($variant)),)*
                    _ => None,
                }
            }
        }

        impl core::fmt::Debug for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                match self.variant_name() {
                    Some(name) => f.write_str(name),
                    None => write!(f, "Unknown({})", self.0),
                }
            }
        }
    };
    (
        $(#[$meta:meta])*
        closed $name:ident {
            $($(#[$vmeta:meta])* $variant:ident = $value:literal => $text:literal,)*
        }
    ) => {
        $(#[$meta])*
        #[repr(u8)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vmeta])* $variant = $value,)*
        }

        impl $name {
            /// The byte on the wire.
            #[must_use]
            pub const fn to_byte(self) -> u8 {
                self as u8
            }

            /// The value a byte names; `None` for any other byte.
            #[must_use]
            pub const fn from_byte(byte: u8) -> Option<Self> {
                match byte {
                    $($value => Some(Self::$variant),)*
                    _ => None,
                }
            }

            /// A short English name, for logs and the CLI.
            #[must_use]
            pub const fn name(self) -> &'static str {
                match self {
                    $(Self::$variant => $text,)*
                }
            }
        }
    };
}
pub(crate) use wire_enum;

/// Reads fields from a payload; every failure names the index of the offending byte.
pub(crate) struct Reader<'a> {
    bytes: &'a [u8],
    position: usize,
}

impl<'a> Reader<'a> {
    pub(crate) const fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, position: 0 }
    }

    /// Index of the next byte, as a detail byte (saturated at 255).
    pub(crate) fn index(&self) -> u8 {
        u8::try_from(self.position).unwrap_or(u8::MAX)
    }

    pub(crate) fn bad(&self) -> ErrorReply {
        ErrorReply::bad_argument(self.index())
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.position >= self.bytes.len()
    }

    pub(crate) fn take<const N: usize>(&mut self) -> Result<[u8; N], ErrorReply> {
        let end = self.position.checked_add(N).ok_or_else(|| self.bad())?;
        let slice = self.bytes.get(self.position..end).ok_or_else(|| self.bad())?;
        let mut out = [0u8; N];
        out.copy_from_slice(slice);
        self.position = end;
        Ok(out)
    }

    pub(crate) fn u8(&mut self) -> Result<u8, ErrorReply> {
        Ok(self.take::<1>()?[0])
    }

    pub(crate) fn u16(&mut self) -> Result<u16, ErrorReply> {
        Ok(u16::from_le_bytes(self.take()?))
    }

    pub(crate) fn i16(&mut self) -> Result<i16, ErrorReply> {
        Ok(i16::from_le_bytes(self.take()?))
    }

    pub(crate) fn u32(&mut self) -> Result<u32, ErrorReply> {
        Ok(u32::from_le_bytes(self.take()?))
    }

    pub(crate) fn i32(&mut self) -> Result<i32, ErrorReply> {
        Ok(i32::from_le_bytes(self.take()?))
    }

    /// Everything not read yet.
    pub(crate) fn rest(&mut self) -> &'a [u8] {
        let rest = self.bytes.get(self.position..).unwrap_or(&[]);
        self.position = self.bytes.len();
        rest
    }

    /// Fails when bytes are left over.
    pub(crate) fn finish(&self) -> Result<(), ErrorReply> {
        if self.is_empty() { Ok(()) } else { Err(self.bad()) }
    }
}

/// The output buffer is too small for the message or the encoded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BufferTooSmall;

impl core::fmt::Display for BufferTooSmall {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("output buffer too small for the message")
    }
}

impl core::error::Error for BufferTooSmall {}

/// The first `N` bytes of `buffer` as an array: a fixed-length message checks the length once
/// and then writes its fields at constant positions.
pub(crate) fn head_mut<const N: usize>(buffer: &mut [u8]) -> Result<&mut [u8; N], BufferTooSmall> {
    buffer.get_mut(..N).and_then(|head| <&mut [u8; N]>::try_from(head).ok()).ok_or(BufferTooSmall)
}

/// Writes `value` little-endian at `at` of a fixed-length message, byte by byte: a message's
/// layout is constant, so after inlining the stores go to fixed addresses, with no bounds check
/// and no copy routine on the AVR (a field past the end is not written; the layouts' `const`
/// asserts keep them inside).
#[inline(always)]
pub(crate) fn put_u16<const M: usize>(out: &mut [u8; M], at: usize, value: u16) {
    let [b0, b1] = value.to_le_bytes();
    if at + 1 < M {
        out[at] = b0;
        out[at + 1] = b1;
    }
}

/// Writes `value` little-endian at `at` of a fixed-length message, as [`put_u16`].
#[inline(always)]
pub(crate) fn put_u32<const M: usize>(out: &mut [u8; M], at: usize, value: u32) {
    let [b0, b1, b2, b3] = value.to_le_bytes();
    if at + 3 < M {
        out[at] = b0;
        out[at + 1] = b1;
        out[at + 2] = b2;
        out[at + 3] = b3;
    }
}

/// Writes `value` little-endian at `at` of a fixed-length message, as [`put_u16`].
#[inline(always)]
pub(crate) fn put_i32<const M: usize>(out: &mut [u8; M], at: usize, value: i32) {
    put_u32(out, at, u32::from_le_bytes(value.to_le_bytes()));
}

/// Writes fields into a buffer.
pub(crate) struct Writer<'a> {
    buffer: &'a mut [u8],
    position: usize,
}

impl<'a> Writer<'a> {
    pub(crate) fn new(buffer: &'a mut [u8]) -> Self {
        Self { buffer, position: 0 }
    }

    pub(crate) const fn len(&self) -> usize {
        self.position
    }

    pub(crate) fn bytes(&mut self, bytes: &[u8]) -> Result<(), BufferTooSmall> {
        let end = self.position.checked_add(bytes.len()).ok_or(BufferTooSmall)?;
        self.buffer.get_mut(self.position..end).ok_or(BufferTooSmall)?.copy_from_slice(bytes);
        self.position = end;
        Ok(())
    }

    pub(crate) fn u8(&mut self, value: u8) -> Result<(), BufferTooSmall> {
        self.bytes(&[value])
    }

    pub(crate) fn u16(&mut self, value: u16) -> Result<(), BufferTooSmall> {
        self.bytes(&value.to_le_bytes())
    }

    pub(crate) fn u32(&mut self, value: u32) -> Result<(), BufferTooSmall> {
        self.bytes(&value.to_le_bytes())
    }

    pub(crate) fn i32(&mut self, value: i32) -> Result<(), BufferTooSmall> {
        self.bytes(&value.to_le_bytes())
    }
}
