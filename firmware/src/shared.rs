//! State shared between the main loop and the interrupt handlers: one type for all of it.
//!
//! A [`Shared`] is reached only with the interrupts off: [`Shared::with`] turns them off
//! around its closure (saving and restoring the I flag, so it nests and also works inside a
//! handler), and a handler, which runs with them off already, may use [`Shared::in_handler`].
//! On this single-core MCU that is exclusive access. It replaces
//! `avr_device::interrupt::Mutex<RefCell<T>>`, whose borrow flag and panic path every call site
//! would inline, and the plain `Cell`s of small values, which cost a critical section each.
#![allow(unsafe_code)] // Reason: the one place that hands out references to interrupt-shared statics.

use core::cell::UnsafeCell;

use crate::chip;

/// A value shared with interrupt handlers (see the module docs).
pub struct Shared<T>(UnsafeCell<T>);

// SAFETY: every reference to the value is made with the interrupts off on the single core and
// does not outlive the closure (`with`) or the handler (`in_handler`) that made it.
unsafe impl<T: Send> Sync for Shared<T> {}

impl<T> Shared<T> {
    /// A shared `value`.
    pub const fn new(value: T) -> Self {
        Self(UnsafeCell::new(value))
    }

    /// Runs `f` on the value with the interrupts off.
    #[inline(always)]
    pub fn with<R>(&self, f: impl FnOnce(&mut T) -> R) -> R {
        let saved = chip::interrupts_off();
        // SAFETY: the interrupts are off, and the reference does not leave `f`.
        let result = f(unsafe { &mut *self.0.get() });
        chip::interrupts_restore(saved);
        result
    }

    /// The value, from an interrupt handler.
    ///
    /// # Safety
    /// Only in an interrupt handler (the interrupts are off there), and the reference must not
    /// outlive it; no other reference to the value may be alive (nested handlers do not exist
    /// on the AVR unless a handler enables the interrupts, which none here does).
    #[inline(always)]
    pub unsafe fn in_handler(&self) -> &mut T {
        // SAFETY: the caller's contract.
        unsafe { &mut *self.0.get() }
    }

    /// A pointer to the value, for a caller whose own protocol gives it exclusive access to a
    /// part of the value with the interrupts on (stated where it is used). Making the pointer is
    /// safe; using it is the caller's responsibility.
    #[inline(always)]
    pub const fn as_ptr(&self) -> *mut T {
        self.0.get()
    }
}

impl<T, const N: usize> Shared<[T; N]> {
    /// Runs `f` on element `index % N` with the interrupts off: [`Shared::with`] for one
    /// element, whose address is worked out in one routine for all callers.
    #[inline(always)]
    pub fn with_element<R>(&self, index: usize, f: impl FnOnce(&mut T) -> R) -> R {
        let saved = chip::interrupts_off();
        // SAFETY: the interrupts are off, and the reference does not leave `f`.
        let result = f(unsafe { &mut *self.element_ptr(index) });
        chip::interrupts_restore(saved);
        result
    }

    /// A pointer to element `index % N` (see [`Shared::as_ptr`] for its use).
    #[inline(never)]
    pub fn element_ptr(&self, index: usize) -> *mut T {
        self.0.get().cast::<T>().wrapping_add(index % N)
    }
}
