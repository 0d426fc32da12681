//! Several servos on one bus, each the joint of its own stack: one [`Bus`] owns the
//! serial port, and each joint's plant host drives its servo through a [`BusJoint`]
//! (a [`Driver`]), all in one process.
//!
//! One tick of the bus, with every joint ticking at the same instants:
//! - the first joint to read in a tick makes one Sync Read of every running joint's state
//!   block; the others whose tick began in the same period of the clock take their state
//!   from it, however long they waited for the bus;
//! - a joint's torque goes out in a Sync Write the moment its gate's event arrives
//!   (carrying every torque queued since the last write): exactly the joints that had an
//!   event, nothing for the others, and no status packet back;
//! - a joint whose run ends on a fault (its limits, its servo's hardware error, a lost
//!   peer) is stopped at its safe torque; with `chain.on_joint_fault = "stop_all"` every
//!   other joint's next read fails, naming that joint, so each stack ends at its safe
//!   stop with the cause said; with "continue" the others go on without it. A Sync Read
//!   that no servo answers is a dead bus: every joint stops.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use plant::{Driver, DriverError, JointState, StopReason};
use protocol::chain::OnJointFault;
use protocol::messages::{monotonic_ns, PlantBus};
use serde::{Deserialize, Serialize};

use crate::arm::{
    check_watchdog, configure, driver_error, goal_units, joint_state, open_bus, setup_error, CurrentMap,
};
use crate::client::{BusError, BusStats, Kind, Servo, SyncReply};
use crate::params::DynamixelParams;
use crate::table::{self, HardwareError};

/// Where a joint is in its run.
#[derive(Debug, Clone, PartialEq)]
enum Phase {
    /// Set up, torque off, before its tick 0.
    Configured,
    /// Torque on, ticking.
    Running,
    /// Its run ended (torque off).
    Ended,
}

/// One joint on the bus.
struct Slot {
    id: u8,
    name: String,
    map: CurrentMap,
    limit_units: i16,
    zero_pulse: i64,
    watchdog_ms: u32,
    phase: Phase,
    /// The latest state read for it, with the round it came from.
    latest: Option<(u64, Result<JointState, DriverError>)>,
    /// Goal Current queued for the next Sync Write.
    queued: Option<i16>,
    stats: BusStats,
}

/// What the whole bus did, for the bus report.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct BusTotals {
    pub sync_reads: u64,
    pub sync_writes: u64,
    /// Joints carried by the Sync Writes, summed.
    pub joints_written: u64,
    pub bytes_written: u64,
    pub bytes_read: u64,
    pub retries: u64,
    pub timeouts: u64,
    pub crc_errors: u64,
    /// Reads a joint took from another joint's Sync Read of the same tick.
    pub shared_reads: u64,
}

struct State {
    servo: Servo,
    joints: Vec<Slot>,
    /// Sync Read rounds so far, and the period of the clock in which the tick that made
    /// the last one began.
    round: u64,
    round_slot: Option<u64>,
    totals: BusTotals,
}

/// The bus: one serial port, the joints on it.
pub struct Bus {
    state: Mutex<State>,
    port: String,
    policy: OnJointFault,
    /// The joints' ticks: every period of CLOCK_MONOTONIC at the host's phase.
    grid: protocol::TickGrid,
}

/// One joint's per-joint settings: its id and its scenario's `[dynamixel]`.
pub struct JointSpec {
    pub name: String,
    pub params: DynamixelParams,
}

impl Bus {
    /// Opens `port` (at the first joint's baud rate) and sets up every joint's servo with
    /// the torque off. `h_s` is the tick every joint runs at, `phase_ns` the phase of its
    /// instants on CLOCK_MONOTONIC (t mod h).
    pub fn open(
        port: &str,
        joints: &[JointSpec],
        policy: OnJointFault,
        h_s: f64,
        phase_ns: u64,
    ) -> Result<Arc<Bus>, DriverError> {
        let first = joints.first().ok_or_else(|| DriverError::stop("a bus with no joint"))?;
        let mut servo = open_bus(&first.params, port)?;
        let mut slots = Vec::with_capacity(joints.len());
        let mut return_delay_us = 0;
        for j in joints {
            let p = &j.params;
            let limit_units = configure(&mut servo, p, port)?;
            return_delay_us = return_delay_us.max(p.return_delay_us);
            servo.write(Kind::Other, table::GOAL_CURRENT, &0i16.to_le_bytes()).map_err(setup_error(
                p.id,
                port,
                "zero Goal Current",
            ))?;
            slots.push(Slot {
                id: p.id,
                name: j.name.clone(),
                map: CurrentMap::new(p),
                limit_units,
                zero_pulse: p.zero_position_pulse,
                watchdog_ms: p.watchdog_ms,
                phase: Phase::Configured,
                latest: None,
                queued: None,
                stats: BusStats::default(),
            });
        }
        servo.set_return_delay(Duration::from_micros(u64::from(return_delay_us)));
        let state =
            State { servo, joints: slots, round: 0, round_slot: None, totals: BusTotals::default() };
        Ok(Arc::new(Bus {
            state: Mutex::new(state),
            port: port.to_owned(),
            policy,
            grid: protocol::TickGrid::of_period_s(h_s, phase_ns),
        }))
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The driver of joint `index` (in the order given to [`Bus::open`]).
    pub fn joint(self: &Arc<Self>, index: usize) -> BusJoint {
        BusJoint { bus: Arc::clone(self), index }
    }

    /// The bus report: the totals, and each joint's counters.
    pub fn report(&self) -> BusReport {
        let s = self.lock();
        BusReport {
            port: self.port.clone(),
            baud_rate: s.servo.baud(),
            on_joint_fault: self.policy.to_string(),
            totals: s.totals.clone(),
            joints: s
                .joints
                .iter()
                .map(|j| JointReport { id: j.id, name: j.name.clone(), bus: j.stats.sample() })
                .collect(),
            // The bus host fills it in from the chain's start line, which keeps it.
            first_fault: None,
        }
    }
}

/// What `plant-dynamixel-bus` writes and prints at the end.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BusReport {
    pub port: String,
    pub baud_rate: u32,
    pub on_joint_fault: String,
    pub totals: BusTotals,
    pub joints: Vec<JointReport>,
    /// The first joint's fault, and what it did to the others.
    pub first_fault: Option<String>,
}

/// One joint's part of the bus report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JointReport {
    pub id: u8,
    pub name: String,
    pub bus: PlantBus,
}

impl BusReport {
    /// Wire time per tick at the bus's baud rate, µs, over `ticks` ticks.
    pub fn wire_us_per_tick(&self, ticks: u64) -> f64 {
        let bytes = self.totals.bytes_written + self.totals.bytes_read;
        crate::client::wire_us(bytes, self.baud_rate) / ticks.max(1) as f64
    }
}

/// One joint's servo on a shared [`Bus`], as the driver of that joint's plant host.
pub struct BusJoint {
    bus: Arc<Bus>,
    index: usize,
}

impl State {
    /// One Sync Read of every running joint, for the ticks that began in period `slot`;
    /// each joint's result is kept for it.
    fn round(&mut self, slot: u64) {
        let ids: Vec<u8> = self.joints.iter().filter(|j| j.phase == Phase::Running).map(|j| j.id).collect();
        let (address, len) = table::STATE_BLOCK;
        let silence = self.servo.take_silence();
        let started = Instant::now();
        let (replies, traffic) = self.servo.sync_read(&ids, address, len);
        let round_trip_us = started.elapsed().as_micros().max(1) as u64;
        self.round += 1;
        self.round_slot = Some(slot);
        let t = &mut self.totals;
        t.sync_reads += 1;
        t.bytes_written += traffic.bytes_written;
        t.bytes_read += traffic.read_by_id.iter().map(|(_, b)| b).sum::<u64>();
        t.retries += traffic.retries;
        t.timeouts += traffic.timeouts;
        t.crc_errors += traffic.crc_errors;
        let dead = !ids.is_empty() && replies.iter().all(|(_, r)| matches!(r, SyncReply::Missing(_)));
        let n = ids.len().max(1) as u64;
        for (id, reply) in replies {
            let Some(at) = self.joints.iter().position(|j| j.id == id) else { continue };
            let result = match reply {
                SyncReply::Data(b) => Ok(joint_state(&b, self.joints[at].zero_pulse)),
                SyncReply::Alert(_) => {
                    let h: HardwareError = self.servo.hardware_error_of(id);
                    Err(DriverError::deactivate(format!("reading the state: {h}")))
                }
                SyncReply::Missing(why) if dead => Err(DriverError::stop(format!(
                    "the bus is dead: no servo of {} answered the Sync Read ({why}); every joint stops",
                    ids.len()
                ))),
                SyncReply::Missing(why) => {
                    Err(DriverError::stop(format!("reading the state: no status in the Sync Read: {why}")))
                }
            };
            let j = &mut self.joints[at];
            let c = &mut j.stats.counts;
            // Each joint's share of the instruction's bytes, its own status packets; the
            // retries and timeouts of the Sync Read it was part of, and its round trip.
            c.packets_written += traffic.packets_written;
            c.bytes_written += traffic.bytes_written / n;
            c.retries += traffic.retries;
            c.timeouts += traffic.timeouts;
            let _ = j.stats.round_trip_us.record(round_trip_us);
            for (_, b) in traffic.read_by_id.iter().filter(|(i, _)| *i == id) {
                c.packets_read += 1;
                c.bytes_read += b;
            }
            if result.is_ok() {
                c.state_reads += 1;
            }
            j.latest = Some((self.round, result));
        }
        self.check_watchdogs(silence);
    }

    /// After a `silence` of the bus, each running joint's Bus Watchdog ([`check_watchdog`]):
    /// a servo it stopped still answers the Sync Read, and a Sync Write has no status to
    /// refuse with, so this read is the only way the joint learns of it. Such a joint's
    /// state becomes its fault.
    fn check_watchdogs(&mut self, silence: Option<Duration>) {
        let round = self.round;
        for j in self.joints.iter_mut() {
            let read_well = matches!(j.latest, Some((r, Ok(_))) if r == round);
            if j.phase != Phase::Running || !read_well {
                continue;
            }
            if let Err(fault) = check_watchdog(&mut self.servo, j.id, silence, j.watchdog_ms) {
                j.latest = Some((round, Err(fault)));
            }
        }
    }

    /// One Sync Write of every queued torque, if any is queued.
    fn flush(&mut self) -> Result<(), BusError> {
        let items: Vec<(u8, Vec<u8>)> =
            self.joints.iter_mut().filter_map(|j| j.queued.take().map(|u| (j.id, u.to_le_bytes().to_vec()))).collect();
        if items.is_empty() {
            return Ok(());
        }
        let traffic = self.servo.sync_write(table::GOAL_CURRENT, &items)?;
        self.totals.sync_writes += 1;
        self.totals.joints_written += items.len() as u64;
        self.totals.bytes_written += traffic.bytes_written;
        let n = items.len() as u64;
        for (id, _) in &items {
            if let Some(j) = self.joints.iter_mut().find(|j| j.id == *id) {
                j.stats.counts.goal_writes += 1;
                j.stats.counts.packets_written += 1;
                j.stats.counts.bytes_written += traffic.bytes_written / n;
            }
        }
        Ok(())
    }
}

impl Driver for BusJoint {
    fn name(&self) -> String {
        let s = self.bus.lock();
        let j = &s.joints[self.index];
        format!("dynamixel id {} ({}) on {}, one of {} on the bus", j.id, j.name, self.bus.port, s.joints.len())
    }

    /// Arms this servo's Bus Watchdog and enables its torque (Goal Current is 0).
    fn activate(&mut self) -> Result<(), DriverError> {
        let mut s = self.bus.lock();
        let (id, watchdog_ms) = (s.joints[self.index].id, s.joints[self.index].watchdog_ms);
        s.servo.id = id;
        let units = (watchdog_ms / table::WATCHDOG_UNIT_MS) as u8;
        let e = |what: &'static str| move |err: BusError| driver_error(&err, format!("{what}: {err}"));
        s.servo.write(Kind::Other, table::BUS_WATCHDOG, &[units]).map_err(e("arming the Bus Watchdog"))?;
        s.servo.write(Kind::Other, table::TORQUE_ENABLE, &[1]).map_err(e("torque on"))?;
        s.joints[self.index].phase = Phase::Running;
        Ok(())
    }

    /// This tick's state: from the Sync Read another joint made for a tick that began in
    /// the same period (taken when this tick began, before waiting for the bus), else
    /// from a Sync Read of its own.
    fn read(&mut self, _t_s: f64) -> Result<JointState, DriverError> {
        let slot = self.bus.grid.slot(monotonic_ns());
        let mut s = self.bus.lock();
        let mine = &s.joints[self.index];
        // A tick in the period of the last Sync Read takes this joint's state from it,
        // also a tick catching up on a late one (the host runs them back to back until
        // they are on time), which took it already. A Sync Read of every servo for each
        // catching-up tick holds the bus for all the joints and makes more of their ticks
        // late: a four-joint chain fell out of step that way and lost its loops.
        let in_last_read = mine.latest.as_ref().is_some_and(|(r, _)| *r == s.round);
        if s.round_slot == Some(slot) && in_last_read {
            s.totals.shared_reads += 1;
        } else {
            s.round(slot);
        }
        match s.joints[self.index].latest.as_ref() {
            Some((_, result)) => result.clone(),
            None => Err(DriverError::stop("reading the state: the Sync Read did not name this joint")),
        }
    }

    fn write(&mut self, torque_nm: f64) -> Result<(), DriverError> {
        let mut s = self.bus.lock();
        let j = &mut s.joints[self.index];
        let (units, clamped) = goal_units(&j.map, j.limit_units, torque_nm);
        if clamped {
            j.stats.counts.clamped += 1;
        }
        j.queued = Some(units);
        s.flush().map_err(|e| driver_error(&e, format!("writing Goal Current (Sync Write): {e}")))
    }

    fn safe_stop(&mut self, reason: &StopReason) {
        let mut s = self.bus.lock();
        let id = s.joints[self.index].id;
        s.joints[self.index].queued = None;
        s.joints[self.index].phase = Phase::Ended;
        s.servo.id = id;
        if let Err(e) = s.servo.write(Kind::Other, table::GOAL_CURRENT, &0i16.to_le_bytes()) {
            if !matches!(e, BusError::Hardware(_)) {
                runtime::say!("plant: dynamixel id {id}: zero Goal Current at the safe stop failed: {e}");
            }
        }
        match s.servo.write(Kind::Other, table::TORQUE_ENABLE, &[0]) {
            Ok(()) | Err(BusError::Hardware(_)) => {}
            Err(e) => runtime::say!(
                "plant: dynamixel id {id}: torque off at the safe stop ({reason}) failed: {e}; its Bus Watchdog stops it"
            ),
        }
    }

    fn bus_stats(&self) -> Option<PlantBus> {
        Some(self.bus.lock().joints[self.index].stats.sample())
    }
}
