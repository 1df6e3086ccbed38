//! Statuses, the per-thread message, and the guards every call runs in: nothing panics across
//! the boundary, and every failure leaves its message for `txav_last_error`.

use std::cell::RefCell;
use std::ffi::{c_char, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

use avatar::AvatarError;

/// Result of a call.
#[repr(C)]
#[allow(non_camel_case_types)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TxavStatus {
    /// Success.
    TXAV_OK = 0,
    /// A null pointer, a size or input the avatar cannot take, or a call out of order.
    TXAV_INVALID_ARGUMENT = 1,
    /// The avatar or FLAME model file is missing, unreadable, damaged or of another format version.
    TXAV_BAD_FILE = 2,
    /// The device refused (out of memory, lost device, missing capability).
    TXAV_GPU = 3,
    /// The frame overflowed the tile bins, which were grown: record it again.
    TXAV_INCOMPLETE = 4,
    /// A bug in the library (a panic caught at the boundary).
    TXAV_INTERNAL = 5,
}

/// A refused or failed call: its status and message.
pub(crate) struct Failure(pub TxavStatus, pub String);

impl From<AvatarError> for Failure {
    fn from(e: AvatarError) -> Self {
        let status = match &e {
            AvatarError::Input(_) | AvatarError::Gpu(engine::Error::Input { .. }) => TxavStatus::TXAV_INVALID_ARGUMENT,
            AvatarError::Gpu(engine::Error::BadFile { .. }) => TxavStatus::TXAV_BAD_FILE,
            AvatarError::Gpu(_) => TxavStatus::TXAV_GPU,
            _ => TxavStatus::TXAV_BAD_FILE,
        };
        Failure(status, e.to_string())
    }
}

impl From<engine::Error> for Failure {
    fn from(e: engine::Error) -> Self {
        let status = match e {
            // Caller data found wrong before anything was recorded (a host image's format, say).
            engine::Error::Input { .. } => TxavStatus::TXAV_INVALID_ARGUMENT,
            engine::Error::BadFile { .. } => TxavStatus::TXAV_BAD_FILE,
            _ => TxavStatus::TXAV_GPU,
        };
        Failure(status, e.to_string())
    }
}

/// A `TXAV_INVALID_ARGUMENT` failure.
pub(crate) fn invalid(message: impl Into<String>) -> Failure {
    Failure(TxavStatus::TXAV_INVALID_ARGUMENT, message.into())
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

/// Sets this thread's message. `try_with` and `try_borrow_mut`, because this runs outside the
/// `catch_unwind` (and may run in a host's thread-local destructor, after ours is gone).
pub(crate) fn set_error(message: &str) {
    let text = CString::new(message.replace('\0', " ")).unwrap_or_default();
    let _ = LAST_ERROR.try_with(|e| e.try_borrow_mut().map(|mut e| *e = text));
}

/// This thread's message ("" outside this thread's lifetime of thread-locals).
pub(crate) fn last_error() -> *const c_char {
    LAST_ERROR.try_with(|e| e.try_borrow().map(|e| e.as_ptr()).ok()).ok().flatten().unwrap_or(c"".as_ptr())
}

/// The text of a caught panic.
fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    let what = panic.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| panic.downcast_ref::<String>().cloned());
    format!("internal error: {}", what.unwrap_or_else(|| "a panic".into()))
}

/// Runs `body` for a call that cannot report a status (an accessor or a `*_destroy`): a panic
/// gives `fallback` and leaves its message for `txav_last_error`.
pub(crate) fn quiet<T>(fallback: T, body: impl FnOnce() -> T) -> T {
    catch_unwind(AssertUnwindSafe(body)).unwrap_or_else(|panic| {
        set_error(&panic_message(&*panic));
        // The payload's own drop may panic: leak it rather than abort the host.
        std::mem::forget(panic);
        fallback
    })
}

/// Runs `body`, turning errors and panics into a status and the last-error text.
pub(crate) fn guard(body: impl FnOnce() -> Result<(), Failure>) -> TxavStatus {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => {
            set_error("");
            TxavStatus::TXAV_OK
        }
        Ok(Err(Failure(status, message))) => {
            set_error(&message);
            status
        }
        Err(panic) => {
            set_error(&panic_message(&*panic));
            // The payload's own drop may panic: leak it rather than abort the host.
            std::mem::forget(panic);
            TxavStatus::TXAV_INTERNAL
        }
    }
}

/// Refuses a null `p`, naming the argument.
pub(crate) fn non_null<T>(p: *const T, name: &str) -> Result<(), Failure> {
    if p.is_null() {
        Err(invalid(format!("argument `{name}` is null")))
    } else {
        Ok(())
    }
}

/// `len` floats at `p` (null with `len` 0 is the empty slice).
///
/// # Safety
/// `p` must point at `len` readable floats unless `len` is 0.
pub(crate) unsafe fn floats<'a>(p: *const f32, len: u32, name: &str) -> Result<&'a [f32], Failure> {
    if len == 0 {
        return Ok(&[]);
    }
    non_null(p, name)?;
    // SAFETY: the caller guarantees `len` readable floats at a non-null `p`.
    Ok(unsafe { std::slice::from_raw_parts(p, len as usize) })
}

/// `N` floats at `p`, which must not be null.
///
/// # Safety
/// `p` must be null or point at `N` readable floats.
pub(crate) unsafe fn array<const N: usize>(p: *const f32, name: &str) -> Result<[f32; N], Failure> {
    non_null(p, name)?;
    // SAFETY: non-null, and the caller guarantees `N` readable floats.
    Ok(unsafe { std::ptr::read_unaligned(p.cast::<[f32; N]>()) })
}

/// Writes `value` through `out`, which the caller checked is not null.
///
/// # Safety
/// `out` must be non-null, writable and aligned for `T`.
pub(crate) unsafe fn put<T>(out: *mut T, value: T) {
    // SAFETY: as the caller guarantees.
    unsafe { out.write(value) }
}

/// The object behind a handle the host passed, shared.
///
/// # Safety
/// `p` must be null or point at a live object not written by another thread during the call.
pub(crate) unsafe fn object<'a, T>(p: *const T, name: &str) -> Result<&'a T, Failure> {
    non_null(p, name)?;
    // SAFETY: non-null and live, as the caller guarantees.
    Ok(unsafe { &*p })
}

/// The object behind a handle the host passed, exclusively.
///
/// # Safety
/// `p` must be null or point at a live object used by no other call during this one.
pub(crate) unsafe fn object_mut<'a, T>(p: *mut T, name: &str) -> Result<&'a mut T, Failure> {
    non_null(p, name)?;
    // SAFETY: non-null, live and not aliased, as the caller guarantees.
    Ok(unsafe { &mut *p })
}
