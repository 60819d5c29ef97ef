//! Process-wide MuJoCo set-up: the library version check and the error/warning handlers.

use crate::error::SimError;
use std::cell::RefCell;
use std::ffi::{CStr, c_char};
use std::sync::OnceLock;

/// How many warning messages each thread keeps (the oldest are dropped first).
const MAX_MESSAGES: usize = 32;

thread_local! {
    static MESSAGES: RefCell<Vec<String>> = const { RefCell::new(Vec::new()) };
}

static READY: OnceLock<Result<(), (i32, i32)>> = OnceLock::new();

/// Checks the library version and installs the handlers, once per process.
///
/// Called by every constructor of [`crate::Model`]; calling it directly is only needed to
/// check the installation early.
///
/// [`ensure_ready`] runs once, before the first model is loaded:
/// - it refuses a `libmujoco` whose `mj_version()` differs from the `mjVERSION_HEADER` the
///   bindings were generated from (bindings against another version read wrong fields
///   silently);
/// - it installs `mju_user_error` and `mju_user_warning`. MuJoCo's default error handler
///   writes `MUJOCO_LOG.TXT`, waits for Enter and exits the process. Ours prints the message
///   to stderr and aborts: it must neither return into MuJoCo (which would continue with a
///   corrupt state) nor unwind through C. Inputs are validated on the Rust side so that this
///   handler is reached only by genuine internal failures (e.g. MuJoCo's stack overflowing).
///   The warning handler keeps the most recent messages of the calling thread, readable with
///   [`take_warning_messages`]; the machine-readable counters are on every step result.
pub fn ensure_ready() -> Result<(), SimError> {
    let state = READY.get_or_init(|| {
        // SAFETY: mj_version has no arguments and returns a constant of the library.
        let library = unsafe { mujoco_sys::mj_version() };
        let bindings = mujoco_sys::mjVERSION_HEADER as i32;
        if library != bindings {
            return Err((library, bindings));
        }
        // SAFETY: plain stores of function pointers into MuJoCo's global handler slots. They
        // happen once, inside OnceLock initialisation, before any model is loaded by this
        // crate, so no MuJoCo call of ours runs concurrently with the store.
        unsafe {
            mujoco_sys::mju_user_error = Some(on_error);
            mujoco_sys::mju_user_warning = Some(on_warning);
        }
        Ok(())
    });
    state.map_err(|(library, bindings)| SimError::VersionMismatch { library, bindings })
}

/// The MuJoCo version this crate was built for, as `mj_version()` reports it (222).
pub fn bound_version() -> i32 {
    mujoco_sys::mjVERSION_HEADER as i32
}

/// Drains the MuJoCo warning messages recorded on the current thread (oldest first).
pub fn take_warning_messages() -> Vec<String> {
    MESSAGES.with(|m| {
        m.try_borrow_mut()
            .map(|mut v| std::mem::take(&mut *v))
            .unwrap_or_default()
    })
}

/// Converts a C message pointer to text (`"(null)"` for a null pointer).
///
/// # Safety
/// `msg` is null or points to a NUL-terminated string that stays valid during the call.
unsafe fn message_text(msg: *const c_char) -> String {
    if msg.is_null() {
        return "(null)".to_owned();
    }
    // SAFETY: guaranteed by the caller.
    unsafe { CStr::from_ptr(msg) }
        .to_string_lossy()
        .into_owned()
}

/// `mju_user_error`: report and abort; never returns into MuJoCo, never unwinds.
unsafe extern "C" fn on_error(msg: *const c_char) {
    // SAFETY: MuJoCo passes a NUL-terminated message buffer valid for this call.
    let text = unsafe { message_text(msg) };
    eprintln!("MuJoCo fatal error: {text} (aborting: MuJoCo cannot continue after mju_error)");
    std::process::abort();
}

/// `mju_user_warning`: remember the message on this thread; never unwinds.
unsafe extern "C" fn on_warning(msg: *const c_char) {
    // SAFETY: MuJoCo passes a NUL-terminated message buffer valid for this call.
    let text = unsafe { message_text(msg) };
    MESSAGES.with(|m| {
        if let Ok(mut v) = m.try_borrow_mut() {
            if v.len() == MAX_MESSAGES {
                v.remove(0);
            }
            v.push(text);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn library_version_matches_bindings() {
        assert!(ensure_ready().is_ok());
        assert_eq!(bound_version(), 222);
    }
}
