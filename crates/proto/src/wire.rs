//! Little-endian field readers and writers shared by the message codecs (protocol §2.4).

use crate::ErrorReply;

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

/// The output buffer is too small for the message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BufferTooSmall;

impl core::fmt::Display for BufferTooSmall {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("output buffer too small for the message")
    }
}

impl core::error::Error for BufferTooSmall {}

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

    pub(crate) fn i16(&mut self, value: i16) -> Result<(), BufferTooSmall> {
        self.bytes(&value.to_le_bytes())
    }

    pub(crate) fn u32(&mut self, value: u32) -> Result<(), BufferTooSmall> {
        self.bytes(&value.to_le_bytes())
    }

    pub(crate) fn i32(&mut self, value: i32) -> Result<(), BufferTooSmall> {
        self.bytes(&value.to_le_bytes())
    }
}
