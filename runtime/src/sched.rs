//! The scheduling of a loop process's threads that are not its loop.

/// The calling thread's SCHED_FIFO priority; None under another policy.
pub fn fifo_priority() -> Option<i32> {
    // SAFETY: reads of the calling thread's (id 0) scheduling into a zeroed sched_param.
    unsafe {
        let mut param: libc::sched_param = std::mem::zeroed();
        (libc::sched_getscheduler(0) == libc::SCHED_FIFO && libc::sched_getparam(0, &mut param) == 0)
            .then_some(param.sched_priority)
    }
}

/// Puts the calling thread under `policy` at `priority`; false if refused.
fn set(policy: libc::c_int, priority: i32) -> bool {
    // SAFETY: sched_setscheduler on the calling thread (id 0) with a valid sched_param.
    unsafe { libc::sched_setscheduler(0, policy, &libc::sched_param { sched_priority: priority }) == 0 }
}

/// Under SCHED_FIFO, raises the calling thread `by` priorities, to at most `at_most`
/// (a thread that must preempt the process it serves); nothing under another policy.
pub fn raise_fifo(by: i32, at_most: i32) {
    if let Some(p) = fifo_priority() {
        set(libc::SCHED_FIFO, (p + by).min(at_most));
    }
}

/// Moves the calling thread to SCHED_FIFO 1 when it runs under SCHED_FIFO above 1 (a
/// helper thread of a realtime loop process: below every loop thread, which preempt it
/// at once, and above the SCHED_OTHER threads, which would otherwise keep it off the CPU
/// while it holds a lock a loop thread waits for), else to SCHED_OTHER.
pub fn below_the_loop() {
    match fifo_priority() {
        Some(p) if p > 1 => set(libc::SCHED_FIFO, 1),
        _ => set(libc::SCHED_OTHER, 0),
    };
}

/// Moves the calling thread to SCHED_OTHER: its realtime part is over (a plant after its
/// last tick). What it still does (ports closed, memory unmapped, files removed, which
/// took a bus host of 16 joints 260 ms at its priority) must not hold the loop's other
/// processes off the CPU while they still pass the end-of-run marker on.
pub fn leave_realtime() {
    if fifo_priority().is_some() {
        set(libc::SCHED_OTHER, 0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy() -> (i32, i32) {
        // SAFETY: reads of the calling thread's scheduling.
        unsafe {
            let mut param: libc::sched_param = std::mem::zeroed();
            libc::sched_getparam(0, &mut param);
            (libc::sched_getscheduler(0), param.sched_priority)
        }
    }

    /// SCHED_FIFO `priority` for the calling thread; false where it is not permitted.
    fn fifo(priority: i32) -> bool {
        // SAFETY: sched_setscheduler on the calling thread with a valid sched_param.
        unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &libc::sched_param { sched_priority: priority }) == 0 }
    }

    /// Each case on a thread of its own (the policy is the thread's).
    fn on_a_thread<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
        std::thread::spawn(f).join().unwrap()
    }

    #[test]
    fn a_helper_of_a_realtime_thread_goes_to_fifo_1_and_of_another_stays_other() {
        assert_eq!(on_a_thread(|| { below_the_loop(); policy() }), (libc::SCHED_OTHER, 0));
        let Some(after) = on_a_thread(|| fifo(52).then(|| { below_the_loop(); policy() })) else {
            crate::say!("SCHED_FIFO is not permitted here: only the SCHED_OTHER case ran");
            return;
        };
        assert_eq!(after, (libc::SCHED_FIFO, 1));
        // At FIFO 1 there is nothing below: SCHED_OTHER, never level with the loop.
        assert_eq!(on_a_thread(|| fifo(1).then(|| { below_the_loop(); policy() })), Some((libc::SCHED_OTHER, 0)));
    }

    #[test]
    fn leaving_realtime_is_sched_other() {
        assert_eq!(on_a_thread(|| { leave_realtime(); policy() }), (libc::SCHED_OTHER, 0));
        if let Some(after) = on_a_thread(|| fifo(51).then(|| { leave_realtime(); policy() })) {
            assert_eq!(after, (libc::SCHED_OTHER, 0));
        }
    }
}
