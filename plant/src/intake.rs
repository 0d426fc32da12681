//! The realtime plant's actuation intake: one thread, with a node of its own in each
//! joint's domain (iceoryx2 ports stay on the thread that made them), that sleeps until a
//! gate notifies, hands each actuation to its joint's host at once, and watches each
//! joint's loop peers between wakes. One stack's plant has one joint; a bus host's one
//! thread serves every joint of the chain, where a thread per joint paid its own wake-ups
//! and its own looks at the same peer processes.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex, MutexGuard};

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use iceoryx2_bb_posix::socket_pair::StreamingSocket;
use protocol::messages::{monotonic_ns, GateActuation, Sample, FLAG_RESUME};
use protocol::services::{Clock, LOOP_READER_BUFFER, NODE_CONTROLLER, NODE_PLANT};
use runtime::peers::{Lost, Process, Watch, WATCH_EVERY};
use runtime::{Reader, Stack, StackError};

use crate::host::{HostError, Intake};
use crate::link::WAIT_SLICE;

/// The peers whose loss stops the plant: without them no torque reaches the arm.
pub(crate) const LOOP_PEERS: [&str; 2] = [NODE_CONTROLLER, protocol::services::NODE_GATE];


/// Under SCHED_FIFO (launch.sh: plant P, controller P + 1, gate P + 2) the calling thread
/// goes to P + 3, above the gate: an actuation is taken the moment the gate notifies it,
/// not when the gate has finished its tick and sleeps. The thread does little per wake (it
/// takes the sample and stamps its arrival). `ARM_INTAKE_BOOST=0` leaves it at P (to
/// measure what it buys).
fn above_the_gate() {
    if std::env::var("ARM_INTAKE_BOOST").is_ok_and(|v| v == "0") {
        return;
    }
    // SAFETY: sched_get_priority_max reads a constant.
    runtime::sched::raise_fifo(3, unsafe { libc::sched_get_priority_max(libc::SCHED_FIFO) });
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// What a joint's link and the intake thread share.
#[derive(Default)]
struct Shared {
    /// The host's intake, from its start to its stop (dropped by the thread at the stop:
    /// the host then takes its driver back).
    intake: Mutex<Option<Intake>>,
    stop: AtomicBool,
    /// The loss the watch saw, until the host takes it.
    lost: Mutex<Option<Lost>>,
    /// The controller's process as the watch last knew it (a restarted one too).
    controller: Mutex<Option<Process>>,
}

/// A joint's side of the intake: its link starts and stops it, and reads what its watch saw.
pub struct JointIntake {
    shared: Arc<Shared>,
    /// Wakes the thread at this joint's stop ([`wake`]).
    wake: StreamingSocket,
    /// The thread's word on this joint after its last drain.
    done: mpsc::Receiver<Result<(), StackError>>,
    /// Held only: the last joint's side gone, the thread is joined.
    _thread: Arc<IntakeThread>,
}

/// The thread, joined once every joint's side is gone.
struct IntakeThread {
    handle: Mutex<Option<std::thread::JoinHandle<()>>>,
    joints: Vec<Arc<Shared>>,
    wake: StreamingSocket,
}

/// Wakes the thread through its wait set, so that a stop is carried out now, not at the
/// next slice. Should the byte not go (the socket full of earlier wakes, which the thread
/// drains at each), the slice's wake still comes.
fn wake(socket: &StreamingSocket) {
    let _ = socket.try_send(&[1]);
}

impl Drop for IntakeThread {
    fn drop(&mut self) {
        for j in &self.joints {
            j.stop.store(true, Ordering::Release);
        }
        wake(&self.wake);
        if let Some(h) = lock(&self.handle).take() {
            let _ = h.join();
        }
    }
}

/// A joint the thread serves: its own node's reader and watch (its listener is kept
/// apart, in the thread's wait set).
struct Slot {
    stack: Stack,
    reader: Reader<GateActuation>,
    watch: Watch,
    restart_controller: bool,
    shared: Arc<Shared>,
    done: Option<mpsc::Sender<Result<(), StackError>>>,
    failed: Option<StackError>,
}

/// Starts one intake thread for the joints on `domains` (each with whether a lost
/// controller may be replaced), and returns once each joint's reader exists (so each
/// stack's start-up wait counts it). Each joint's side, in their order; on a failure, the
/// index of the joint whose ports could not be made (0 when the thread itself could not
/// start) with the error.
pub fn start(domains: &[(String, bool)], clock: Clock) -> Result<Vec<JointIntake>, (usize, HostError)> {
    let joints: Vec<Arc<Shared>> = domains.iter().map(|_| Arc::default()).collect();
    let (dones, done_rxs): (Vec<_>, Vec<_>) = domains.iter().map(|_| mpsc::channel()).unzip();
    let (ready_tx, ready_rx) = mpsc::channel();
    let (domains, thread_joints) = (domains.to_vec(), joints.clone());
    // A joint's stop wakes the thread at once (`wake`); otherwise it wakes on a gate's
    // notification or after one joint's slice, to look at every joint's peers (each at
    // most every WATCH_EVERY), as one stack's does: a slice N times shorter, for a stop
    // seen as soon, woke it 400 times a second more at 8 joints.
    let socket_failed = |e: &dyn std::fmt::Debug| (0, HostError::Intake(format!("creating the socket pair that wakes it: {e:?}")));
    let (wake_tx, wake_rx) = StreamingSocket::create_pair().map_err(|e| socket_failed(&e))?;
    let wakes = (0..joints.len()).map(|_| wake_tx.duplicate()).collect::<Result<Vec<_>, _>>();
    let wakes = wakes.map_err(|e| socket_failed(&e))?;
    let handle = std::thread::Builder::new()
        .name("actuation".into())
        .spawn(move || {
            let slots = domains
                .iter()
                .zip(thread_joints)
                .zip(dones)
                .enumerate()
                .map(|(i, (((domain, restart), shared), done))| {
                    Slot::open(domain, clock, *restart, shared, done).map_err(|e| (i, e))
                })
                .collect::<Result<Vec<_>, _>>();
            match slots {
                Ok(slots) => {
                    let _ = ready_tx.send(Ok(()));
                    let (listeners, slots): (Vec<_>, Vec<_>) = slots.into_iter().unzip();
                    serve(&listeners, &wake_rx, slots, clock);
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            }
        })
        .map_err(|e| (0, HostError::Intake(format!("starting the thread: {e}"))))?;
    let thread = Arc::new(IntakeThread { handle: Mutex::new(Some(handle)), joints: joints.clone(), wake: wake_tx });
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(joints
            .into_iter()
            .zip(done_rxs)
            .zip(wakes)
            .map(|((shared, done), wake)| JointIntake { shared, wake, done, _thread: thread.clone() })
            .collect()),
        Ok(Err((i, e))) => Err((i, e.into())),
        Err(_) => Err((0, HostError::Intake("the thread ended during start-up".into()))),
    }
}

/// The thread's loop: woken by any joint's gate, by a joint's stop (`woken`) or every
/// [`WAIT_SLICE`], each joint's actuations handed on, its stop carried out, its peers
/// watched; over once every joint has stopped.
fn serve(listeners: &[Listener<ipc::Service>], woken: &StreamingSocket, mut slots: Vec<Slot>, clock: Clock) {
    if clock == Clock::Realtime {
        above_the_gate();
    }
    // SIGINT and SIGTERM are the host's to see; this thread stops when told.
    let waitset = WaitSetBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<ipc::Service>();
    let waitset = match waitset {
        Ok(w) => w,
        Err(e) => return fail_all(&mut slots, StackError::on("creating the intake's wait set")(e)),
    };
    let mut guards = Vec::with_capacity(listeners.len());
    for l in listeners {
        match waitset.attach_notification(l) {
            Ok(g) => guards.push(g),
            Err(e) => return fail_all(&mut slots, StackError::on("attaching an actuation listener")(e)),
        }
    }
    let _slice = match waitset.attach_interval(WAIT_SLICE) {
        Ok(g) => g,
        Err(e) => return fail_all(&mut slots, StackError::on("attaching the intake's interval")(e)),
    };
    let stops = match waitset.attach_notification(woken) {
        Ok(g) => g,
        Err(e) => return fail_all(&mut slots, StackError::on("attaching the intake's wake socket")(e)),
    };
    loop {
        let woke = waitset.wait_and_process_once(|id| {
            for (l, g) in listeners.iter().zip(&guards) {
                if id.has_event_from(g) {
                    // The events say only "look"; the readers are drained below.
                    let _ = l.try_wait(|_| {});
                }
            }
            if id.has_event_from(&stops) {
                // A stop flag is set; the bytes only woke the thread.
                let mut bytes = [0u8; 64];
                while woken.try_receive(&mut bytes).is_ok_and(|n| n > 0) {}
            }
            CallbackProgression::Continue
        });
        // An interrupted wait (EINTR) is a wake like any other.
        if let Err(e) = woke.map(|_: WaitSetRunResult| ()) {
            return fail_all(&mut slots, StackError::on("waiting in the intake's wait set")(e));
        }
        let mut running = false;
        for s in &mut slots {
            running |= s.serve();
        }
        if !running {
            // The nodes' teardown follows: off the loop's priority.
            runtime::sched::leave_realtime();
            return;
        }
    }
}

/// A failure of the thread itself: every joint's stop answers with it.
fn fail_all(slots: &mut [Slot], e: StackError) {
    for s in slots.iter_mut() {
        lock(&s.shared.intake).take();
        if let Some(done) = s.done.take() {
            let _ = done.send(Err(StackError { what: e.what.clone(), detail: e.detail.clone() }));
        }
    }
}

impl Slot {
    fn open(
        domain: &str,
        clock: Clock,
        restart_controller: bool,
        shared: Arc<Shared>,
        done: mpsc::Sender<Result<(), StackError>>,
    ) -> Result<(Listener<ipc::Service>, Self), StackError> {
        let stack = Stack::join(domain, NODE_PLANT, clock)?;
        let reader = stack.reader::<GateActuation>(LOOP_READER_BUFFER)?;
        let listener = stack.listener_of::<GateActuation>()?;
        let slot = Self {
            stack,
            reader,
            watch: Watch::new(&LOOP_PEERS, WATCH_EVERY),
            restart_controller,
            shared,
            done: Some(done),
            failed: None,
        };
        Ok((listener, slot))
    }

    /// One wake for this joint: its actuations handed on, then its stop (after that last
    /// drain) or a look at its peers. Whether it still runs.
    fn serve(&mut self) -> bool {
        if self.done.is_none() {
            return false;
        }
        let stopping = self.shared.stop.load(Ordering::Acquire);
        if self.failed.is_none() {
            if let Err(e) = self.drain() {
                self.failed = Some(e);
            }
        }
        if stopping {
            lock(&self.shared.intake).take();
            if let Some(done) = self.done.take() {
                let _ = done.send(self.failed.take().map_or(Ok(()), Err));
            }
            return false;
        }
        if self.failed.is_none() {
            match self.watch.check(&self.stack) {
                Ok(Some(l)) => {
                    if self.restart_controller && l.peer == NODE_CONTROLLER {
                        self.watch.forget(NODE_CONTROLLER);
                    }
                    *lock(&self.shared.lost) = Some(l);
                }
                Ok(None) => {}
                Err(e) => self.failed = Some(e),
            }
            *lock(&self.shared.controller) = self.watch.process(NODE_CONTROLLER);
        }
        true
    }

    /// Every actuation queued, to the host's intake (none before the host started it).
    fn drain(&mut self) -> Result<(), StackError> {
        let Some(intake) = lock(&self.shared.intake).clone() else { return Ok(()) };
        while let Some(a) = self.reader.take()? {
            if !a.is_end() {
                intake(&a, monotonic_ns());
                if self.restart_controller && a.flags & FLAG_RESUME != 0 {
                    // The gate resumed the loop with a new controller: watch it.
                    self.watch.rewatch(NODE_CONTROLLER);
                }
            }
        }
        Ok(())
    }
}

impl JointIntake {
    /// From now on each actuation goes to `intake` the moment it arrives.
    pub fn begin(&self, intake: Intake) {
        *lock(&self.shared.intake) = Some(intake);
    }

    /// The loss seen since the last call, reported once.
    pub fn take_lost(&self) -> Option<Lost> {
        lock(&self.shared.lost).take()
    }

    /// The controller's process as the watch last knew it.
    pub fn controller(&self) -> Option<Process> {
        *lock(&self.shared.controller)
    }

    /// Stops this joint's intake after a last drain: once this returns, the host's intake
    /// is dropped (the host takes its driver back).
    pub fn finish(self) -> Result<(), HostError> {
        self.shared.stop.store(true, Ordering::Release);
        wake(&self.wake);
        match self.done.recv() {
            Ok(result) => Ok(result?),
            Err(_) => Err(HostError::Intake("the thread ended before this joint's stop".into())),
        }
    }
}

impl Drop for JointIntake {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        wake(&self.wake);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::services::NODE_GATE;

    /// A joint whose ports cannot be made is named by its index, not the first joint.
    #[test]
    fn a_joint_whose_ports_cannot_be_made_is_the_one_named() {
        let good = format!("intakebad{}_{}", std::process::id(), monotonic_ns() % 1_000_000);
        let Err((i, e)) = start(&[(good.clone(), false), ("no/such domain".into(), false)], Clock::Stepped) else {
            panic!("a domain name with a slash and a space was taken");
        };
        assert_eq!(i, 1, "{e}");
        runtime::remove_domain_files(&good);
    }

    /// Two joints' actuations through one intake thread: each reaches its own joint's
    /// intake, one sent before the host began it is held for it, and each joint's stop
    /// takes its last actuations and drops its intake while the other joint goes on.
    #[test]
    fn one_thread_hands_each_joints_actuations_to_that_joint_and_stops_each_alone() {
        let base = format!("intake{}_{}", std::process::id(), monotonic_ns() % 1_000_000);
        let domains: Vec<String> = (1..=2).map(|j| format!("{base}j{j}")).collect();
        let gates: Vec<Stack> = domains.iter().map(|d| Stack::join(d, NODE_GATE, Clock::Stepped).unwrap()).collect();
        let mut writers: Vec<_> = gates.iter().map(|g| g.writer::<GateActuation>().unwrap()).collect();
        let joints = start(&[(domains[0].clone(), false), (domains[1].clone(), false)], Clock::Stepped).unwrap();
        let taken: Arc<Mutex<Vec<(usize, u64)>>> = Arc::default();
        let intakes: Vec<Intake> = (0..2)
            .map(|j| {
                let taken = taken.clone();
                Arc::new(move |a: &GateActuation, _at: u64| lock(&taken).push((j, a.tick))) as Intake
            })
            .collect();
        let act = |tick| GateActuation { tick, ..Default::default() };
        writers[1].send(act(10)).unwrap();
        for (joint, intake) in joints.iter().zip(&intakes) {
            joint.begin(intake.clone());
        }
        for tick in 0..3 {
            writers[0].send(act(tick)).unwrap();
        }
        let mut joints = joints.into_iter();
        let (first, second) = (joints.next().unwrap(), joints.next().unwrap());
        first.finish().unwrap();
        assert_eq!(Arc::strong_count(&intakes[0]), 1, "joint 1's intake dropped at its stop");
        assert_eq!(Arc::strong_count(&intakes[1]), 2, "joint 2's still in use");
        writers[1].send(act(11)).unwrap();
        second.finish().unwrap();
        assert_eq!(Arc::strong_count(&intakes[1]), 1);
        let taken = lock(&taken).clone();
        let of = |j: usize| taken.iter().filter(|(i, _)| *i == j).map(|(_, t)| *t).collect::<Vec<_>>();
        assert_eq!((of(0), of(1)), (vec![0, 1, 2], vec![10, 11]));
        drop((writers, gates));
        for d in &domains {
            runtime::remove_domain_files(d);
        }
    }
}
