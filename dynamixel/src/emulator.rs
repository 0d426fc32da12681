//! An emulated X-series servo: the device side of protocol 2.0 for one id, the control
//! table subset the driver uses, and the arm of SPEC §1 integrated under the commanded
//! current in wall-clock time. It answers on any byte stream (a pseudo-terminal in the
//! `dxl-emulator` tool), so the driver under test runs through the real serial path.
//!
//! What it emulates, as the e-Manual describes the XM540-W270:
//! - Ping (model number, firmware), Read, Write, Reboot; status packets with the error
//!   byte; the alert bit while a hardware error is set;
//! - EEPROM (addresses below 64) refuses writes while Torque Enable is 1 (Access Error);
//! - current control: torque = the torque constant × Goal Current, clamped to the Current
//!   Limit, only while Torque Enable is 1 (else the link swings free);
//! - the Bus Watchdog: with torque on, a gap between instruction packets longer than the
//!   watchdog stops the servo (zero current), sets the watchdog to 255 (−1), and Goal
//!   Current refuses writes with a Data Range Error until 0 is written to it; time the
//!   emulator's own process was not running (a loaded or paused machine) is skipped, as a
//!   servo's processor never loses it ([`EmulatedServo::absent`]);
//! - an overload (injected) sets Hardware Error Status bit 5 and clears Torque Enable;
//!   only a Reboot clears it;
//! - Return Delay Time, and optionally the byte time at the baud rate, before a reply;
//! - Sync Read (each servo named answers, in the order named) and Sync Write (each servo
//!   named takes its own slice, no status).
//!
//! [`Chain`] puts several servos on one stream, as a daisy chain behind one adapter: each
//! id with its own arm and faults, the replies to one Sync Read one after another.

use std::time::{Duration, Instant};

use plant::{Arm, ArmState};
use protocol::Scenario;

use crate::packet::{status_packet, Packet, Parsed};
use crate::params::DynamixelParams;
use crate::table::{self, instruction, HardwareError, StatusError, ALERT};

/// Faults to inject, seeded so a run can be repeated.
#[derive(Debug, Clone, Default)]
pub struct Faults {
    pub seed: u64,
    /// Probability that a reply goes out with a corrupted CRC.
    pub crc_error_rate: f64,
    /// Probability that a reply is not sent at all.
    pub drop_rate: f64,
    /// Probability that a reply is held `delay` before it goes out.
    pub delay_rate: f64,
    pub delay: Duration,
    /// An overload shutdown at this state read (the n-th read of Present Current…).
    pub overload_at_read: Option<u64>,
}

/// What the emulator counts (printed when it stops, and written by `--end-json`).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct EmulatorCounts {
    pub packets: u64,
    pub bad_crc_in: u64,
    pub replies: u64,
    pub state_reads: u64,
    pub goal_writes: u64,
    /// Sync Reads that named this servo, and Sync Writes that carried its Goal Current.
    pub sync_reads: u64,
    pub sync_goal_writes: u64,
    pub injected_crc: u64,
    pub injected_drops: u64,
    pub injected_delays: u64,
    pub watchdog_expiries: u64,
    /// The longest the torque was on with no packet arriving, µs: a driver that enables
    /// the torque only at tick 0 keeps it at about a tick.
    pub torque_on_silence_max_us: u64,
    /// Stretches in which the emulator itself was not running (its process not
    /// scheduled: a loaded or paused machine), and the longest, µs. A servo has its own
    /// processor: that time is not the host's silence, so the watchdog does not count it.
    pub absences: u64,
    pub absence_max_us: u64,
}

/// The servo.
pub struct EmulatedServo {
    id: u8,
    model: u16,
    ram: [u8; 256],
    arm: Arm,
    torque_constant_nm_a: f64,
    /// Wall time of the arm's state, since the start.
    t_s: f64,
    started: Instant,
    last_packet: Instant,
    rng: u64,
    faults: Faults,
    pub counts: EmulatorCounts,
    /// The byte time at this baud rate is waited before each reply (None: reply at once).
    pub byte_time_baud: Option<u32>,
}

/// Reply to send, and when.
pub struct Reply {
    pub bytes: Vec<u8>,
    /// Hold the reply this long (Return Delay Time, byte time, an injected delay).
    pub after: Duration,
}

const INTEGRATION_STEP_S: f64 = 1e-4;

impl EmulatedServo {
    /// A servo with id `id` driving the arm of `scenario` (from its initial state, with
    /// q = 0 at position 0), with the XM540-W270's defaults in its control table.
    pub fn new(scenario: &Scenario, d: &DynamixelParams, faults: Faults) -> Self {
        let mut ram = [0u8; 256];
        ram[table::MODEL_NUMBER as usize..][..2].copy_from_slice(&d.model.to_le_bytes());
        ram[6] = 52; // firmware version
        ram[7] = d.id;
        ram[table::RETURN_DELAY_TIME as usize] = 250;
        ram[table::OPERATING_MODE as usize] = 3; // position control, the factory default
        ram[table::CURRENT_LIMIT as usize..][..2].copy_from_slice(&table::CURRENT_LIMIT_MAX.to_le_bytes());
        let now = Instant::now();
        Self {
            id: d.id,
            model: d.model,
            ram,
            arm: Arm::new(scenario),
            torque_constant_nm_a: d.torque_constant_nm_a,
            t_s: 0.0,
            started: now,
            last_packet: now,
            rng: faults.seed.max(1).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            faults,
            counts: EmulatorCounts::default(),
            byte_time_baud: None,
        }
    }

    pub fn id(&self) -> u8 {
        self.id
    }

    fn u8_at(&self, a: u16) -> u8 {
        self.ram[a as usize]
    }

    fn i16_at(&self, a: u16) -> i16 {
        i16::from_le_bytes([self.ram[a as usize], self.ram[a as usize + 1]])
    }

    fn torque_enabled(&self) -> bool {
        self.u8_at(table::TORQUE_ENABLE) == 1
    }

    fn watchdog_expired(&self) -> bool {
        self.u8_at(table::BUS_WATCHDOG) == table::WATCHDOG_FIRED
    }

    /// The current the motor drives now, A.
    fn current_a(&self) -> f64 {
        if !self.torque_enabled() || self.watchdog_expired() {
            return 0.0;
        }
        let limit = u16::from_le_bytes([self.ram[38], self.ram[39]]) as i32;
        let goal = (self.i16_at(table::GOAL_CURRENT) as i32).clamp(-limit, limit);
        goal as f64 * table::CURRENT_UNIT_A
    }

    /// Integrates the arm up to `now` under the current it drives, and runs the Bus
    /// Watchdog.
    pub fn advance_to(&mut self, now: Instant) {
        let wd = self.u8_at(table::BUS_WATCHDOG);
        if self.torque_enabled() && (1..=127).contains(&wd) {
            let limit = Duration::from_millis(u64::from(wd) * u64::from(table::WATCHDOG_UNIT_MS));
            if now.duration_since(self.last_packet) > limit {
                self.ram[table::BUS_WATCHDOG as usize] = table::WATCHDOG_FIRED;
                self.ram[table::GOAL_CURRENT as usize..][..2].copy_from_slice(&0i16.to_le_bytes());
                self.counts.watchdog_expiries += 1;
            }
        }
        let target = now.duration_since(self.started).as_secs_f64();
        let torque = self.torque_constant_nm_a * self.current_a();
        while self.t_s + 1e-12 < target {
            let h = (target - self.t_s).min(INTEGRATION_STEP_S);
            self.arm.step(self.t_s, h, torque);
            self.t_s += h;
        }
        let s: ArmState = self.arm.state();
        let pos = (s.q_rad / table::POSITION_UNIT_RAD).round() as i32;
        let vel = (s.q_dot_rad_s / table::VELOCITY_UNIT_RAD_S).round() as i32;
        let cur = (self.current_a() / table::CURRENT_UNIT_A).round() as i16;
        self.ram[table::PRESENT_CURRENT as usize..][..2].copy_from_slice(&cur.to_le_bytes());
        self.ram[table::PRESENT_VELOCITY as usize..][..4].copy_from_slice(&vel.to_le_bytes());
        self.ram[table::PRESENT_POSITION as usize..][..4].copy_from_slice(&pos.to_le_bytes());
    }

    /// Whether the motor is driving (torque on, no watchdog stop).
    pub fn driving(&self) -> bool {
        self.torque_enabled() && !self.watchdog_expired()
    }

    /// The emulator was not running for `gap` (it could not have seen a packet arrive):
    /// the watchdog's and the silence's clocks skip it. The arm still moves through it.
    pub fn absent(&mut self, gap: Duration) {
        self.last_packet += gap;
        self.counts.absences += 1;
        self.counts.absence_max_us = self.counts.absence_max_us.max(gap.as_micros() as u64);
    }

    /// The joint as the emulator has it (for tests).
    pub fn arm_state(&self) -> ArmState {
        self.arm.state()
    }

    fn chance(&mut self, p: f64) -> bool {
        if p <= 0.0 {
            return false;
        }
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        (self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64 <= p
    }

    fn error_byte(&self, e: Option<StatusError>) -> u8 {
        let alert = if self.u8_at(table::HARDWARE_ERROR_STATUS) != 0 { ALERT } else { 0 };
        alert | e.map_or(0, |e| e as u8)
    }

    /// Handles what arrived; the reply, if one is due.
    pub fn on_parsed(&mut self, parsed: Parsed, now: Instant) -> Option<Reply> {
        match parsed {
            Parsed::BadCrc { id } if id == self.id => {
                self.counts.bad_crc_in += 1;
                self.last_packet = now;
                Some(self.reply(self.error_byte(Some(StatusError::CrcError)), &[]))
            }
            Parsed::BadCrc { .. } => None,
            Parsed::Packet(p) if p.id == self.id || p.id == 0xFE => {
                self.counts.packets += 1;
                self.advance_to(now);
                if self.torque_enabled() {
                    let silence = now.saturating_duration_since(self.last_packet).as_micros() as u64;
                    self.counts.torque_on_silence_max_us = self.counts.torque_on_silence_max_us.max(silence);
                }
                // Any instruction packet feeds the watchdog.
                self.last_packet = now;
                let (error, params) = self.execute(&p);
                // Broadcast instructions get no status, but a Sync Read gets one from
                // each servo it names.
                let answers = p.id == self.id || (p.instruction == instruction::SYNC_READ && error.is_none());
                answers.then(|| self.reply(self.error_byte(error), &params))
            }
            Parsed::Packet(_) => None,
        }
    }

    fn execute(&mut self, p: &Packet) -> (Option<StatusError>, Vec<u8>) {
        match p.instruction {
            instruction::PING => (None, vec![self.model as u8, (self.model >> 8) as u8, self.ram[6]]),
            instruction::READ => {
                let (Some(a), Some(n)) = (le16(&p.params, 0), le16(&p.params, 2)) else {
                    return (Some(StatusError::DataLengthError), Vec::new());
                };
                if a as usize + n as usize > self.ram.len() {
                    return (Some(StatusError::AccessError), Vec::new());
                }
                if (a, n) == table::STATE_BLOCK {
                    self.state_read();
                }
                (None, self.ram[a as usize..][..n as usize].to_vec())
            }
            instruction::WRITE => {
                let Some(a) = le16(&p.params, 0) else { return (Some(StatusError::DataLengthError), Vec::new()) };
                let data = &p.params[2..];
                (self.write(a, data).err(), Vec::new())
            }
            instruction::SYNC_READ => {
                // Address, length, then the ids asked; this servo answers if it is among them.
                let (Some(a), Some(n)) = (le16(&p.params, 0), le16(&p.params, 2)) else {
                    return (Some(StatusError::DataLengthError), Vec::new());
                };
                if !p.params[4..].contains(&self.id) || a as usize + n as usize > self.ram.len() {
                    return (Some(StatusError::AccessError), Vec::new());
                }
                self.counts.sync_reads += 1;
                if (a, n) == table::STATE_BLOCK {
                    self.state_read();
                }
                (None, self.ram[a as usize..][..n as usize].to_vec())
            }
            instruction::SYNC_WRITE => {
                // Address, length, then (id, `length` bytes) per servo; this servo takes
                // its own slice, if it is named. No status either way.
                let (Some(a), Some(n)) = (le16(&p.params, 0), le16(&p.params, 2)) else {
                    return (Some(StatusError::DataLengthError), Vec::new());
                };
                let n = n as usize;
                let mine =
                    p.params.get(4..).unwrap_or_default().chunks(n + 1).find(|c| c.len() == n + 1 && c[0] == self.id);
                if let Some(chunk) = mine.map(|c| c[1..].to_vec()) {
                    if self.write(a, &chunk).is_ok() && a == table::GOAL_CURRENT {
                        self.counts.sync_goal_writes += 1;
                    }
                }
                (None, Vec::new())
            }
            instruction::REBOOT => {
                // RAM back to its defaults; the hardware error is gone.
                for a in 64..self.ram.len() {
                    self.ram[a] = 0;
                }
                (None, Vec::new())
            }
            _ => (Some(StatusError::InstructionError), Vec::new()),
        }
    }

    /// A read of the state block: the n-th, for the injected overload.
    fn state_read(&mut self) {
        self.counts.state_reads += 1;
        if self.faults.overload_at_read == Some(self.counts.state_reads) {
            self.ram[table::HARDWARE_ERROR_STATUS as usize] = HardwareError::OVERLOAD;
            self.ram[table::TORQUE_ENABLE as usize] = 0;
        }
    }

    fn write(&mut self, a: u16, data: &[u8]) -> Result<(), StatusError> {
        let end = a as usize + data.len();
        if data.is_empty() || end > self.ram.len() || a < 7 || (a < 64 && a + data.len() as u16 > 64) {
            return Err(StatusError::AccessError);
        }
        if a < 64 && self.torque_enabled() {
            // EEPROM is locked while the torque is on.
            return Err(StatusError::AccessError);
        }
        if a == table::GOAL_CURRENT && self.watchdog_expired() {
            return Err(StatusError::DataRangeError);
        }
        if a == table::TORQUE_ENABLE && data[0] == 1 && self.u8_at(table::HARDWARE_ERROR_STATUS) != 0 {
            // After a shutdown only a Reboot brings the torque back.
            return Err(StatusError::ResultFail);
        }
        if a == table::BUS_WATCHDOG && data[0] > 127 && data[0] != 0 {
            return Err(StatusError::DataRangeError);
        }
        if a == table::GOAL_CURRENT && data.len() >= 2 {
            self.counts.goal_writes += 1;
        }
        self.ram[a as usize..end].copy_from_slice(data);
        Ok(())
    }

    fn reply(&mut self, error: u8, params: &[u8]) -> Reply {
        let mut bytes = status_packet(self.id, error, params);
        let mut after = Duration::from_micros(2 * u64::from(self.u8_at(table::RETURN_DELAY_TIME)));
        if let Some(baud) = self.byte_time_baud {
            after += Duration::from_nanos(bytes.len() as u64 * 10 * 1_000_000_000 / u64::from(baud.max(1)));
        }
        if self.chance(self.faults.drop_rate) {
            self.counts.injected_drops += 1;
            return Reply { bytes: Vec::new(), after };
        }
        if self.chance(self.faults.crc_error_rate) {
            self.counts.injected_crc += 1;
            let n = bytes.len();
            bytes[n - 1] ^= 0x5A;
        }
        if self.chance(self.faults.delay_rate) {
            self.counts.injected_delays += 1;
            after += self.faults.delay;
        }
        self.counts.replies += 1;
        Reply { bytes, after }
    }
}

/// Several servos on one stream: a daisy chain behind one adapter (one servo is a chain
/// of one).
pub struct Chain {
    pub servos: Vec<EmulatedServo>,
    /// A pulled cable: after this many reads of the state block (a Read or a Sync Read,
    /// each one), no packet reaches any servo and none answers.
    pub silent_after_reads: Option<u64>,
    state_reads: u64,
}

impl Chain {
    /// The servos, each with its own id.
    pub fn new(servos: Vec<EmulatedServo>) -> Self {
        Self { servos, silent_after_reads: None, state_reads: 0 }
    }

    /// Every servo handles what arrived; the replies in the order they go out, each with
    /// the delay after the one before it (a Sync Read's replies follow each other in the
    /// order the ids were named, each after its servo's Return Delay Time and byte time).
    pub fn on_parsed(&mut self, parsed: Parsed, now: Instant) -> Vec<Reply> {
        if let Parsed::Packet(p) = &parsed {
            let block = [table::STATE_BLOCK.0.to_le_bytes(), table::STATE_BLOCK.1.to_le_bytes()].concat();
            let reads_state = matches!(p.instruction, instruction::READ | instruction::SYNC_READ)
                && p.params.get(..4) == Some(block.as_slice());
            self.state_reads += u64::from(reads_state);
        }
        if self.silent_after_reads.is_some_and(|n| self.state_reads > n) {
            // The cable is out: nothing arrives, nothing goes back.
            for s in &mut self.servos {
                s.counts.injected_drops += 1;
            }
            return Vec::new();
        }
        let order: Vec<u8> = match &parsed {
            Parsed::Packet(p) if p.instruction == instruction::SYNC_READ => {
                p.params.get(4..).unwrap_or_default().to_vec()
            }
            _ => Vec::new(),
        };
        let mut replies: Vec<(u8, Reply)> =
            self.servos.iter_mut().filter_map(|s| s.on_parsed(parsed.clone(), now).map(|r| (s.id(), r))).collect();
        replies.sort_by_key(|(id, _)| order.iter().position(|o| o == id).unwrap_or(usize::MAX));
        replies.into_iter().map(|(_, r)| r).collect()
    }

    pub fn advance_to(&mut self, now: Instant) {
        for s in &mut self.servos {
            s.advance_to(now);
        }
    }

    /// The emulator was not running for `gap`: no servo counts it as the host's silence.
    pub fn absent(&mut self, gap: Duration) {
        for s in &mut self.servos {
            s.absent(gap);
        }
    }

    /// Whether any servo's motor is driving.
    pub fn driving(&self) -> bool {
        self.servos.iter().any(EmulatedServo::driving)
    }
}

fn le16(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes([*b.get(at)?, *b.get(at + 1)?]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::packet::{instruction_packet, Parser};

    fn servo() -> EmulatedServo {
        EmulatedServo::new(&Scenario::paper(), &DynamixelParams::default(), Faults::default())
    }

    fn ask(s: &mut EmulatedServo, instr: u8, params: &[u8], now: Instant) -> Packet {
        let mut parser = Parser::default();
        parser.push(&instruction_packet(1, instr, params));
        let parsed = parser.next_packet().unwrap();
        let reply = s.on_parsed(parsed, now).expect("a reply");
        let mut back = Parser::default();
        back.push(&reply.bytes);
        match back.next_packet() {
            Some(Parsed::Packet(p)) => p,
            other => panic!("bad reply {other:?}"),
        }
    }

    fn write(addr: u16, data: &[u8]) -> Vec<u8> {
        [addr.to_le_bytes().as_slice(), data].concat()
    }

    #[test]
    fn ping_answers_the_model_and_eeprom_locks_with_the_torque() {
        let mut s = servo();
        let t = Instant::now();
        let r = ask(&mut s, instruction::PING, &[], t);
        assert_eq!(&r.params, &[0, 0x60, 0x04, 52], "error byte, then model 1120 LE, firmware");
        assert_eq!(ask(&mut s, instruction::WRITE, &write(11, &[0]), t).params, [0]);
        assert_eq!(ask(&mut s, instruction::WRITE, &write(64, &[1]), t).params, [0]);
        let r = ask(&mut s, instruction::WRITE, &write(11, &[3]), t);
        assert_eq!(r.params, [StatusError::AccessError as u8], "EEPROM with the torque on");
    }

    #[test]
    fn the_watchdog_stops_the_servo_and_refuses_goals_until_cleared() {
        let mut s = servo();
        let t = Instant::now();
        ask(&mut s, instruction::WRITE, &write(11, &[0]), t);
        ask(&mut s, instruction::WRITE, &write(98, &[2]), t); // 40 ms
        ask(&mut s, instruction::WRITE, &write(64, &[1]), t);
        ask(&mut s, instruction::WRITE, &write(102, &500i16.to_le_bytes()), t);
        s.advance_to(t + Duration::from_millis(30));
        assert!(s.current_a() > 1.0, "fed in time: still driving");
        s.advance_to(t + Duration::from_millis(50));
        assert_eq!(s.current_a(), 0.0, "stopped by the watchdog");
        let later = t + Duration::from_millis(51);
        let r = ask(&mut s, instruction::WRITE, &write(102, &100i16.to_le_bytes()), later);
        assert_eq!(r.params, [StatusError::DataRangeError as u8]);
        ask(&mut s, instruction::WRITE, &write(98, &[0]), later);
        let r = ask(&mut s, instruction::WRITE, &write(102, &100i16.to_le_bytes()), later);
        assert_eq!(r.params, [0], "accepted once the watchdog is cleared");
    }

    /// Time the emulator was not running is not the host's silence: the packet that
    /// waited for it feeds the watchdog, and the gap is counted as the emulator's.
    #[test]
    fn the_watchdog_does_not_count_time_the_emulator_was_not_running() {
        let armed = || {
            let mut s = servo();
            let t = Instant::now();
            ask(&mut s, instruction::WRITE, &write(98, &[2]), t); // 40 ms
            ask(&mut s, instruction::WRITE, &write(64, &[1]), t);
            ask(&mut s, instruction::WRITE, &write(102, &500i16.to_le_bytes()), t);
            (s, t)
        };
        let (mut host_silent, t) = armed();
        ask(&mut host_silent, instruction::WRITE, &write(102, &400i16.to_le_bytes()), t + Duration::from_millis(60));
        assert_eq!((host_silent.counts.watchdog_expiries, host_silent.current_a()), (1, 0.0), "60 ms of silence");
        let (mut emulator_away, t) = armed();
        emulator_away.absent(Duration::from_millis(59));
        let r = ask(
            &mut emulator_away,
            instruction::WRITE,
            &write(102, &400i16.to_le_bytes()),
            t + Duration::from_millis(60),
        );
        assert_eq!((r.params.as_slice(), emulator_away.counts.watchdog_expiries), (&[0u8][..], 0));
        assert!(emulator_away.current_a() > 0.5, "still driving");
        assert_eq!((emulator_away.counts.absences, emulator_away.counts.absence_max_us), (1, 59_000));
        assert!(
            emulator_away.counts.torque_on_silence_max_us <= 1_000,
            "{:?}",
            emulator_away.counts.torque_on_silence_max_us
        );
    }

    #[test]
    fn an_overload_raises_the_alert_and_only_a_reboot_clears_it() {
        let faults = Faults { overload_at_read: Some(2), ..Default::default() };
        let mut s = EmulatedServo::new(&Scenario::paper(), &DynamixelParams::default(), faults);
        let t = Instant::now();
        ask(&mut s, instruction::WRITE, &write(64, &[1]), t);
        let block = [126u16.to_le_bytes(), 10u16.to_le_bytes()].concat();
        assert_eq!(ask(&mut s, instruction::READ, &block, t).params[0], 0);
        assert_eq!(ask(&mut s, instruction::READ, &block, t).params[0], ALERT, "the alert bit");
        assert_eq!(ask(&mut s, instruction::READ, &write(70, &[1, 0]), t).params, [ALERT, HardwareError::OVERLOAD]);
        assert_eq!(ask(&mut s, instruction::READ, &write(64, &[1, 0]), t).params[1], 0, "torque went off");
        ask(&mut s, instruction::REBOOT, &[], t);
        assert_eq!(ask(&mut s, instruction::READ, &write(70, &[1, 0]), t).params, [0, 0]);
    }

    #[test]
    fn sync_read_answers_for_this_id_only() {
        let mut s = servo();
        let t = Instant::now();
        let mut parser = Parser::default();
        let params = [126u16.to_le_bytes().as_slice(), &10u16.to_le_bytes(), &[3, 1, 5]].concat();
        parser.push(&instruction_packet(0xFE, instruction::SYNC_READ, &params));
        let reply = s.on_parsed(parser.next_packet().unwrap(), t).expect("id 1 is asked");
        let mut back = Parser::default();
        back.push(&reply.bytes);
        let Some(Parsed::Packet(p)) = back.next_packet() else { panic!("no status") };
        assert_eq!((p.id, p.params.len()), (1, 11), "error byte and the 10-byte block");
        let mut parser = Parser::default();
        let params = [126u16.to_le_bytes().as_slice(), &10u16.to_le_bytes(), &[3, 5]].concat();
        parser.push(&instruction_packet(0xFE, instruction::SYNC_READ, &params));
        assert!(s.on_parsed(parser.next_packet().unwrap(), t).is_none(), "not asked: silent");
    }

    fn chain_of(ids: &[u8]) -> Chain {
        let servos = ids
            .iter()
            .map(|&id| {
                let d = DynamixelParams { id, ..DynamixelParams::default() };
                EmulatedServo::new(&Scenario::paper(), &d, Faults::default())
            })
            .collect();
        Chain::new(servos)
    }

    fn parsed(id: u8, instr: u8, params: &[u8]) -> Parsed {
        let mut parser = Parser::default();
        parser.push(&instruction_packet(id, instr, params));
        parser.next_packet().expect("a whole packet")
    }

    fn status_id(r: &Reply) -> u8 {
        let mut back = Parser::default();
        back.push(&r.bytes);
        match back.next_packet() {
            Some(Parsed::Packet(p)) => p.id,
            other => panic!("bad reply {other:?}"),
        }
    }

    #[test]
    fn a_chain_answers_a_sync_read_in_the_order_named_and_takes_each_slice_of_a_sync_write() {
        let mut c = chain_of(&[1, 2, 3]);
        let t = Instant::now();
        let (a, n) = table::STATE_BLOCK;
        let read = [a.to_le_bytes().as_slice(), &n.to_le_bytes(), &[3, 1]].concat();
        let replies = c.on_parsed(parsed(0xFE, instruction::SYNC_READ, &read), t);
        assert_eq!(replies.iter().map(status_id).collect::<Vec<_>>(), [3, 1], "named order; id 2 not asked");
        let counts: Vec<(u64, u64)> = c.servos.iter().map(|s| (s.counts.sync_reads, s.counts.state_reads)).collect();
        assert_eq!(counts, [(1, 1), (0, 0), (1, 1)]);

        for s in &mut c.servos {
            let id = s.id();
            assert!(s.on_parsed(parsed(id, instruction::WRITE, &write(64, &[1])), t).is_some());
        }
        let items = [&[1u8][..], &100i16.to_le_bytes(), &[3], &(-50i16).to_le_bytes()].concat();
        let sync = [table::GOAL_CURRENT.to_le_bytes().as_slice(), &2u16.to_le_bytes(), &items].concat();
        assert!(c.on_parsed(parsed(0xFE, instruction::SYNC_WRITE, &sync), t).is_empty(), "no status to a Sync Write");
        let goals: Vec<i16> = c.servos.iter().map(|s| s.i16_at(table::GOAL_CURRENT)).collect();
        assert_eq!(goals, [100, 0, -50], "each servo its own slice, id 2 untouched");
        let writes: Vec<u64> = c.servos.iter().map(|s| s.counts.sync_goal_writes).collect();
        assert_eq!(writes, [1, 0, 1]);
    }

    #[test]
    fn a_chain_holds_each_reply_its_byte_time_and_an_overload_stops_one_servo() {
        let mut c = chain_of(&[1, 2]);
        c.servos[1] = EmulatedServo::new(
            &Scenario::paper(),
            &DynamixelParams { id: 2, ..DynamixelParams::default() },
            Faults { overload_at_read: Some(2), ..Faults::default() },
        );
        for s in &mut c.servos {
            s.byte_time_baud = Some(1_000_000);
            s.ram[table::RETURN_DELAY_TIME as usize] = 0;
        }
        let t = Instant::now();
        let (a, n) = table::STATE_BLOCK;
        let read = [a.to_le_bytes().as_slice(), &n.to_le_bytes(), &[1, 2]].concat();
        let first = c.on_parsed(parsed(0xFE, instruction::SYNC_READ, &read), t);
        // A 10-byte block's status is 21 bytes: 210 µs at 1 Mbaud, 10 bits a byte.
        assert!(
            first.iter().all(|r| r.after == Duration::from_micros(210)),
            "{:?}",
            first.iter().map(|r| r.after).collect::<Vec<_>>()
        );
        let second = c.on_parsed(parsed(0xFE, instruction::SYNC_READ, &read), t);
        let errors: Vec<u8> = second.iter().map(|r| r.bytes[8]).collect();
        assert_eq!(errors, [0, ALERT], "only id 2 raises the alert");
        assert!(
            c.servos[0].u8_at(table::HARDWARE_ERROR_STATUS) == 0
                && c.servos[1].u8_at(table::HARDWARE_ERROR_STATUS) != 0
        );
    }

    #[test]
    fn current_moves_the_arm_by_the_torque_constant() {
        // Against the arm model itself: the same torque for the same time.
        let scenario = Scenario::paper();
        let mut s = servo();
        let t = Instant::now();
        ask(&mut s, instruction::WRITE, &write(11, &[0]), t);
        ask(&mut s, instruction::WRITE, &write(64, &[1]), t);
        let units: i16 = 744; // 2.001 A
        ask(&mut s, instruction::WRITE, &write(102, &units.to_le_bytes()), t);
        let start = s.t_s;
        s.advance_to(t + Duration::from_millis(200));
        let mut arm = Arm::new(&scenario);
        arm.step(0.0, start, 0.0);
        let torque = DynamixelParams::default().torque_constant_nm_a * f64::from(units) * table::CURRENT_UNIT_A;
        let mut tt = start;
        while tt + 1e-12 < s.t_s {
            let h = (s.t_s - tt).min(INTEGRATION_STEP_S);
            arm.step(tt, h, torque);
            tt += h;
        }
        assert!((arm.state().q_rad - s.arm_state().q_rad).abs() < 1e-9);
        assert!(s.arm_state().q_rad != scenario.initial().q_rad, "the arm moved");
    }
}
