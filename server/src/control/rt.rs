//! Real-time plumbing for the control thread on Linux: absolute-deadline sleep with
//! `clock_nanosleep(TIMER_ABSTIME)`, minimal timer slack, SCHED_FIFO and mlockall when the
//! system permits them.
//!
//! These are libc calls with no safe wrapper in std; each `unsafe` block is a plain FFI call
//! on values owned by the caller.
#![allow(unsafe_code)]

use softarm_hardware::rig::Clock;

/// CLOCK_MONOTONIC, with sleeps to absolute deadlines (no drift from relative sleeps).
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    start: libc::timespec,
}

fn now_timespec() -> libc::timespec {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: ts is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts
}

/// CLOCK_MONOTONIC now, s since its own (boot-time) epoch: the clock V4L2 stamps buffers on.
pub fn monotonic_s() -> f64 {
    let ts = now_timespec();
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

impl MonotonicClock {
    pub fn new() -> Self {
        Self { start: now_timespec() }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now_s(&self) -> f64 {
        let t = now_timespec();
        (t.tv_sec - self.start.tv_sec) as f64 + (t.tv_nsec - self.start.tv_nsec) as f64 * 1e-9
    }

    fn sleep_until(&self, deadline_s: f64) {
        let total_ns = self.start.tv_nsec as i128 + (deadline_s.max(0.0) * 1e9) as i128;
        let target = libc::timespec {
            tv_sec: self.start.tv_sec + (total_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (total_ns % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: target is a valid timespec; a null remain pointer is allowed with TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &target,
                    std::ptr::null_mut(),
                )
            };
            if rc != libc::EINTR {
                return;
            }
        }
    }
}

/// What the real-time setup achieved, for one log line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtReport {
    pub timer_slack: bool,
    pub sched_fifo: bool,
    pub mlockall: bool,
}

impl RtReport {
    pub fn describe(&self) -> String {
        let yes_no = |b: bool| if b { "yes" } else { "no (not permitted)" };
        format!(
            "control thread: SCHED_FIFO {}, mlockall {}, timer slack 1 ns {}",
            yes_no(self.sched_fifo),
            yes_no(self.mlockall),
            yes_no(self.timer_slack)
        )
    }
}

/// Tunes the calling thread for the loop. Each step is best-effort.
pub fn setup_current_thread(priority: i32, lock_memory: bool) -> RtReport {
    // SAFETY: PR_SET_TIMERSLACK takes an unsigned long by value and affects only this thread.
    let timer_slack = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) } == 0;
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: param is a valid sched_param; pid 0 means the calling thread.
    let sched_fifo = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0;
    // SAFETY: mlockall takes flags by value.
    let mlockall = lock_memory && unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0;
    RtReport {
        timer_slack,
        sched_fifo,
        mlockall,
    }
}

/// The kernel's clock tick rate, for CPU times read from /proc.
pub fn clock_ticks_per_second() -> f64 {
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if hz > 0 {
        hz as f64
    } else {
        100.0
    }
}

/// Free bytes on the file system that holds `dir` (for an unprivileged user).
pub fn free_bytes(dir: &std::path::Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt as _;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    // SAFETY: `c` is a valid NUL-terminated path and `stat` a properly sized out-parameter.
    let mut stat: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: as above; statvfs only writes into `stat`.
    if unsafe { libc::statvfs(c.as_ptr(), &mut stat) } != 0 {
        return None;
    }
    // (u64 on this target; the conversion is for those where statvfs's fields are narrower.)
    #[allow(clippy::useless_conversion)]
    Some(u64::from(stat.f_bavail).saturating_mul(u64::from(stat.f_frsize)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeps_to_an_absolute_deadline() {
        let clock = MonotonicClock::new();
        let t0 = clock.now_s();
        clock.sleep_until(t0 + 0.003);
        assert!(clock.now_s() >= t0 + 0.003);
        // A deadline in the past returns at once.
        clock.sleep_until(0.0);
    }
}
