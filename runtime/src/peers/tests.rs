use std::time::{Duration, Instant};

use protocol::messages::PlantState;
use protocol::services::{bridge_for, NODE_CONTROLLER, NODE_GATE};
use protocol::topology::BRIDGE_FOR_PLANT;

use crate::stack::Stack;

use super::nodes::*;
use super::process::*;
use super::startup::*;
use super::watch::*;
use super::*;

/// A child that has exited but is not reaped yet is a zombie: gone to the watch,
/// though `kill(pid, 0)` still answers for it.
#[test]
fn a_zombie_is_not_alive() {
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let pid = child.id() as i32;
    // Wait for the exit without reaping it (WNOWAIT leaves the zombie in place).
    // SAFETY: waitid on our own child with a zeroed siginfo to fill.
    let rc = unsafe {
        let mut info: libc::siginfo_t = std::mem::zeroed();
        libc::waitid(libc::P_PID, pid as libc::id_t, &mut info, libc::WEXITED | libc::WNOWAIT)
    };
    assert_eq!(rc, 0);
    assert_eq!(proc_stat(pid).map(|s| s.state), Some('Z'));
    assert!(!process_exists(pid), "a zombie counted as alive");
    child.wait().unwrap();
    assert!(!process_exists(pid));
    assert!(process_exists(std::process::id() as i32));
}

/// A process seen alive (its pidfd kept) that then exits is dead at the next look,
/// before its parent reaps it, and after.
#[test]
fn a_peer_seen_alive_is_dead_once_it_exits() {
    let mut child = std::process::Command::new("sleep").arg("30").spawn().unwrap();
    let p = Process::of(child.id() as i32);
    assert!(p.alive());
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(p.pid, libc::SIGKILL) };
    // Wait for the exit without reaping it (WNOWAIT leaves the zombie in place).
    // SAFETY: waitid on our own child with a zeroed siginfo to fill.
    let rc = unsafe {
        let mut info: libc::siginfo_t = std::mem::zeroed();
        libc::waitid(libc::P_PID, p.pid as libc::id_t, &mut info, libc::WEXITED | libc::WNOWAIT)
    };
    assert_eq!(rc, 0);
    assert!(!p.alive(), "a peer that exited counted as alive while a zombie");
    child.wait().unwrap();
    assert!(!p.alive(), "a reaped peer counted as alive");
}

/// A pid the kernel has given to a newer process is not the peer: the start time
/// kept when the peer was seen no longer matches. (The kernel cannot be made to hand
/// out a given pid, so the newer process is this one, seen with another start.)
#[test]
fn a_reused_pid_is_not_the_peer() {
    let me = Process::of(std::process::id() as i32);
    let start = me.start.expect("/proc/self/stat has a start time");
    assert!(me.alive() && !me.stopped());
    let earlier = Process { start: Some(start.saturating_sub(1)), ..me };
    assert!(!earlier.alive(), "a process that started at another time took the pid over");
    // A stopped child is stopped under its own start, not under a stale one.
    let mut child = std::process::Command::new("sleep").arg("30").spawn().unwrap();
    let c = Process::of(child.id() as i32);
    // SAFETY: signals to our own child.
    unsafe { libc::kill(c.pid, libc::SIGSTOP) };
    let until = std::time::Instant::now() + Duration::from_secs(10);
    while !c.stopped() && std::time::Instant::now() < until {
        std::thread::yield_now();
    }
    assert!(c.stopped() && c.alive(), "a stopped child is stopped and alive");
    assert!(!Process { start: c.start.map(|s| s + 1), ..c }.stopped());
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!c.alive(), "a reaped child is gone");
}

/// The table's ports are the ones the check looks at: a controller that has opened
/// nothing is missing exactly its three, and opening one takes it off the list.
#[test]
fn the_wait_reads_the_topology_table() {
    use protocol::topology::PORTS;
    let domain = format!("rtpeers{}", std::process::id());
    let plant = Stack::join(&domain, protocol::services::NODE_PLANT, protocol::Clock::Stepped).unwrap();
    let check = StartupCheck::open(&plant).unwrap();
    for p in PORTS.iter().filter(|p| p.before_tick0).chain(BRIDGE_FOR_PLANT.iter()) {
        assert!(check.owners(p.kind, p.service).is_some(), "the wait does not look at the {}", p.describe());
    }
    let controller = Stack::join(&domain, NODE_CONTROLLER, protocol::Clock::Stepped).unwrap();
    let missing = check.missing_of(&plant, &[NODE_CONTROLLER]).unwrap();
    assert_eq!(
        missing,
        ["controller: running, but has not opened its reader of arm/plant/state, listener on \
          arm/plant/state/notify, writer of arm/controller/command yet"]
    );
    let _reader = controller.reader::<PlantState>(1).unwrap();
    let missing = check.missing_of(&plant, &[NODE_CONTROLLER]).unwrap();
    assert!(missing[0].contains("its listener on arm/plant/state/notify, writer of"), "{missing:?}");
    drop((_reader, controller, check, plant));
    crate::stack::remove_domain_files(&domain);
}

fn table(alive: &[(&str, i32)]) -> NodeTable {
    let mut t = NodeTable::default();
    for (i, &(name, pid)) in alive.iter().enumerate() {
        t.alive.entry(name.to_owned()).or_default().push(i as u128);
        t.pids.entry(name.to_owned()).or_default().push(pid);
    }
    t
}

const PEERS: [&str; 3] = [NODE_CONTROLLER, NODE_GATE, "plant"];

#[test]
fn a_peer_never_seen_is_lost_only_once_the_run_has_begun() {
    let mut w = Watch::new(&PEERS, WATCH_EVERY);
    let before = Instant::now();
    // Nothing heard: an absent peer may not have started yet.
    assert_eq!(w.gone_unseen(&table(&[]), before), None);
    w.heard(NODE_GATE);
    // A list read before the first sample cannot tell "gone" from "not yet".
    assert_eq!(w.gone_unseen(&table(&[]), before), None);
    let after = Instant::now();
    w.learn(&table(&[(NODE_GATE, 11)]));
    let lost = w.gone_unseen(&table(&[(NODE_GATE, 11)]), after).expect("the controller left");
    assert_eq!((lost.peer, lost.state), (NODE_CONTROLLER, PeerState::Absent));
}

#[test]
fn an_ended_or_carried_peer_is_not_lost_unseen() {
    let mut w = Watch::new(&PEERS, WATCH_EVERY);
    w.heard("plant");
    w.ended(NODE_CONTROLLER);
    w.ended("plant");
    let now = Instant::now();
    // The gate is beyond a bridge that is still here.
    let carried = table(&[(&bridge_for(NODE_GATE), 12)]);
    assert_eq!(w.gone_unseen(&carried, now), None);
    assert_eq!(w.gone_unseen(&table(&[]), now).map(|l| l.peer), Some(NODE_GATE));
}

#[test]
fn every_peer_learned_is_all_seen() {
    let mut w = Watch::new(&PEERS, WATCH_EVERY);
    assert!(!w.all_seen());
    w.learn(&table(&[(NODE_CONTROLLER, 1), (NODE_GATE, 2)]));
    assert_eq!(w.unseen(), vec!["plant"]);
    w.learn(&table(&[("plant", 3)]));
    assert!(w.all_seen() && w.unseen().is_empty());
}

/// A peer seen dead stays the same loss at every later look (its node list was read
/// once, at the first), and a rewatch of it starts over.
#[test]
fn a_lost_peer_is_the_same_loss_at_every_look_until_rewatched() {
    let domain = format!("rtlost{}", std::process::id());
    let me = Stack::join(&domain, NODE_GATE, protocol::Clock::Stepped).unwrap();
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let pid = child.id() as i32;
    child.wait().unwrap();
    let mut w = Watch::new(&["plant"], Duration::ZERO);
    w.learn(&table(&[("plant", pid)]));
    let first = w.check(&me).unwrap().expect("the plant's process is gone");
    assert_eq!((first.peer, first.state), ("plant", PeerState::Absent));
    for _ in 0..3 {
        assert_eq!(w.check(&me).unwrap(), Some(first), "a later look");
    }
    w.rewatch("plant");
    w.learn(&table(&[("plant", std::process::id() as i32)]));
    assert_eq!(w.check(&me).unwrap(), None, "the rewatched plant is this live process");
    drop(me);
    crate::stack::remove_domain_files(&domain);
}

/// The watch's kept answer lasts for its look only: a process that dies is dead to the
/// next look (and to `alive` at once).
#[test]
fn a_kept_answer_of_alive_lasts_one_look() {
    let mut child = std::process::Command::new("sleep").arg("30").spawn().unwrap();
    let p = Process::of(child.id() as i32);
    assert!(p.alive_kept((20, 1)));
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!p.alive(), "alive is never kept");
    assert!(p.alive_kept((20, 1)), "the look's own answer is kept for the rest of it");
    assert!(!p.alive_kept((20, 2)), "the killed and reaped process is dead to the next look");
}

/// Two watches whose first looks were 7 ms apart look in the same period from then on
/// (one grid for every watch of a process), so a process serving a chain's joints looks
/// at a shared peer once a period, not once for each group of watches.
#[test]
fn watches_begun_apart_look_in_the_same_period() {
    let domain = format!("rtgrid{}", std::process::id());
    let stack = Stack::join(&domain, NODE_CONTROLLER, protocol::Clock::Stepped).unwrap();
    let mut first = Watch::new(&[NODE_GATE], WATCH_EVERY);
    let mut second = Watch::new(&[NODE_GATE], WATCH_EVERY);
    first.check(&stack).unwrap();
    std::thread::sleep(Duration::from_millis(7));
    second.check(&stack).unwrap();
    let (mut together, mut apart) = (0, 0);
    let until = Instant::now() + 4 * WATCH_EVERY;
    while Instant::now() < until {
        let (a, b) = (first.last_check, second.last_check);
        first.check(&stack).unwrap();
        second.check(&stack).unwrap();
        match (first.last_check != a, second.last_check != b) {
            (true, true) => together += 1,
            (false, false) => {}
            // A period's start between the two calls, microseconds apart (rare): one looks
            // at this call, the other at the next.
            _ => apart += 1,
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(together >= 3 && apart <= 2, "{together} looks together and {apart} apart in 4 periods");
    drop(stack);
    crate::stack::remove_domain_files(&domain);
}
