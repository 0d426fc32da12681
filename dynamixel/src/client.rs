//! The bus side of the driver: one servo over `dynamixel2`, with a bounded wait for each
//! reply, a retry budget, and the bus statistics.
//!
//! `dynamixel2` 0.9.1's `Bus::read` waits the reply's transfer time plus a flat 34 ms
//! (the official SDK's margin) before it gives up (`src/bus.rs`, `read_status_response`):
//! one lost reply would cost a 1 kHz loop 34 ticks. Its lower-level calls take a deadline
//! (`write_instruction`, then `read_status_response_deadline`), so every transaction here
//! waits the transfer time of both packets, the servo's Return Delay Time, and
//! `reply_timeout_ms`, no more.

use std::time::{Duration, Instant};

use dynamixel2::{Bus, InvalidMessage, ReadError};
use hdrhistogram::Histogram;
use protocol::messages::PlantBus;

use crate::table::{self, instruction, HardwareError, StatusError, ALERT};

/// What a transaction is for, for the statistics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// The state block read every tick.
    StateRead,
    /// Goal Current, on events.
    GoalWrite,
    /// Everything else: set-up, safe stop, error status.
    Other,
}

/// The bus traffic of a run: the counters as the plant publishes them (`ArmPlantBus`:
/// answered transactions per [`Kind`], packets and bytes each way, retries, timeouts,
/// CRC errors, refusals, clamps), and the round trip of each answered transaction, µs.
#[derive(Debug, Clone)]
pub struct BusStats {
    pub counts: PlantBus,
    pub round_trip_us: Histogram<u64>,
}

impl Default for BusStats {
    fn default() -> Self {
        Self {
            counts: PlantBus::default(),
            // Constant, valid bounds: 1 µs to 10 s at 3 significant digits.
            round_trip_us: Histogram::new_with_bounds(1, 10_000_000, 3).expect("valid histogram bounds"),
        }
    }
}

impl BusStats {
    fn answered(&mut self, kind: Kind) {
        let c = &mut self.counts;
        match kind {
            Kind::StateRead => c.state_reads += 1,
            Kind::GoalWrite => c.goal_writes += 1,
            Kind::Other => c.other += 1,
        }
    }

    /// The counters with the round-trip percentiles, as the plant publishes them.
    pub fn sample(&self) -> PlantBus {
        let h = &self.round_trip_us;
        let q = |p: f64| if h.is_empty() { 0.0 } else { h.value_at_quantile(p) as f64 };
        PlantBus {
            round_trip_p50_us: q(0.5),
            round_trip_p99_us: q(0.99),
            round_trip_max_us: if h.is_empty() { 0.0 } else { h.max() as f64 },
            ..self.counts
        }
    }
}

/// Why a transaction failed.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("no valid reply after {attempts} attempts ({timeouts} timed out after {wait_us} µs each, {crc} corrupted): {last}")]
    NoReply { attempts: u32, timeouts: u32, crc: u32, wait_us: u64, last: String },
    #[error("the servo refused the instruction: {0}")]
    Refused(&'static str),
    #[error("{0}")]
    Hardware(HardwareError),
    #[error("serial port: {0}")]
    Io(String),
}

/// One servo on one bus.
pub struct Servo {
    bus: Bus<Vec<u8>, Vec<u8>>,
    pub id: u8,
    baud: u32,
    reply_timeout: Duration,
    return_delay: Duration,
    retries: u32,
    pub stats: BusStats,
    silence: Silence,
}

/// The bus's silences as a servo's Bus Watchdog counts them: the gaps between the
/// instruction packets the host sends.
#[derive(Debug, Default, Clone, Copy)]
struct Silence {
    /// When the last instruction packet went out (None: none yet).
    last_sent: Option<Instant>,
    /// The longest gap between two packets since [`Silence::take`].
    longest_gap: Duration,
}

impl Silence {
    fn sent(&mut self, now: Instant) {
        if let Some(t) = self.last_sent {
            self.longest_gap = self.longest_gap.max(now.saturating_duration_since(t));
        }
        self.last_sent = Some(now);
    }

    /// The longest silence since the previous take: the longest gap between packets, or
    /// the one since the last packet if longer (None before the first packet).
    fn take(&mut self, now: Instant) -> Option<Duration> {
        let gap = std::mem::take(&mut self.longest_gap);
        self.last_sent.map(|t| now.saturating_duration_since(t).max(gap))
    }
}

/// Bytes of an instruction packet with `params` parameters (header 4, id, length 2,
/// instruction, CRC 2), before stuffing.
fn instruction_bytes(params: usize) -> u64 {
    10 + params as u64
}

/// Bytes of a status packet (one more: the error byte).
fn status_bytes(params: usize) -> u64 {
    11 + params as u64
}

fn transfer_time(bytes: u64, baud: u32) -> Duration {
    Duration::from_nanos(bytes * 10 * 1_000_000_000 / u64::from(baud.max(1)))
}

impl Servo {
    /// Opens `port` at `baud` for servo `id`.
    pub fn open(port: &str, baud: u32, id: u8, reply_timeout: Duration, retries: u32) -> Result<Self, BusError> {
        let bus = Bus::open(port, baud).map_err(|e| BusError::Io(format!("opening {port} at {baud} bit/s: {e}")))?;
        Ok(Self {
            bus,
            id,
            baud,
            reply_timeout,
            return_delay: Duration::ZERO,
            retries,
            stats: BusStats::default(),
            silence: Silence::default(),
        })
    }

    /// The servo answers after this delay (its Return Delay Time); waits include it.
    pub fn set_return_delay(&mut self, delay: Duration) {
        self.return_delay = delay;
    }

    /// The longest the bus was silent since the previous call: the longest gap between two
    /// instruction packets, or since the last one if that is longer (None before the first).
    /// A servo's Bus Watchdog counts the same silences from its side, so a stall of the
    /// host is seen even when a packet (a Sync Write after the stall) went out since.
    pub fn take_silence(&mut self) -> Option<Duration> {
        self.silence.take(Instant::now())
    }

    /// Writes one instruction packet to `id` (0xFE: every servo), and notes when.
    fn send(&mut self, id: u8, instr: u8, params: &[u8]) -> Result<(), dynamixel2::WriteError> {
        self.silence.sent(Instant::now());
        self.bus.write_instruction(id, instr, params.len(), |buf| buf.copy_from_slice(params))
    }

    /// How long one attempt waits for its reply.
    pub fn attempt_wait(&self, params: usize, reply_params: usize) -> Duration {
        transfer_time(instruction_bytes(params) + status_bytes(reply_params), self.baud)
            + self.return_delay
            + self.reply_timeout
    }

    /// One instruction and its status packet, retried within the budget. Returns the
    /// reply's parameters. A status with the alert bit set is a hardware error.
    fn transact(&mut self, kind: Kind, instr: u8, params: &[u8], reply_params: usize) -> Result<Vec<u8>, BusError> {
        let wait = self.attempt_wait(params.len(), reply_params);
        let (mut timeouts, mut crc) = (0u32, 0u32);
        let mut last = String::new();
        for attempt in 0..=self.retries {
            if attempt > 0 {
                self.stats.counts.retries += 1;
            }
            let start = Instant::now();
            self.send(self.id, instr, params)
                .map_err(|e| BusError::Io(format!("writing to the bus: {e}")))?;
            self.stats.counts.packets_written += 1;
            self.stats.counts.bytes_written += instruction_bytes(params.len());
            match self.bus.read_status_response_deadline(start + wait) {
                Ok(status) => {
                    let (error, alert, reply) = (status.error(), status.alert(), status.parameters().to_vec());
                    self.stats.counts.packets_read += 1;
                    self.stats.counts.bytes_read += status_bytes(reply.len());
                    // A status with fewer parameters than this instruction's reply is the late
                    // answer to an earlier attempt (status packets do not say what they
                    // answer): not this reply. Counted with the timeouts, and retried.
                    if StatusError::from_byte(error).is_none() && reply.len() < reply_params {
                        self.stats.counts.timeouts += 1;
                        timeouts += 1;
                        last = format!(
                            "a late reply to an earlier attempt ({} bytes, {reply_params} expected)",
                            reply.len()
                        );
                        continue;
                    }
                    let _ = self.stats.round_trip_us.record(start.elapsed().as_micros().max(1) as u64);
                    if let Some(e) = StatusError::from_byte(error) {
                        self.stats.counts.status_errors += 1;
                        return Err(BusError::Refused(e.name()));
                    }
                    self.stats.answered(kind);
                    if alert {
                        return Err(BusError::Hardware(self.hardware_error()));
                    }
                    return Ok(reply);
                }
                Err(ReadError::Io(e)) if e.kind() == std::io::ErrorKind::TimedOut => {
                    self.stats.counts.timeouts += 1;
                    timeouts += 1;
                    last = format!("timed out after {} µs", wait.as_micros());
                }
                Err(ReadError::InvalidMessage(InvalidMessage::InvalidChecksum(e))) => {
                    self.stats.counts.packets_read += 1;
                    self.stats.counts.crc_errors += 1;
                    crc += 1;
                    last = format!("CRC error ({e})");
                }
                Err(ReadError::MotorError(e)) => {
                    // dynamixel2 checks the error number itself (not the alert bit).
                    self.stats.counts.packets_read += 1;
                    self.stats.counts.status_errors += 1;
                    if has_alert(e.raw) {
                        return Err(BusError::Hardware(self.hardware_error()));
                    }
                    let name = StatusError::from_byte(e.raw).map_or("unknown status error", |s| s.name());
                    return Err(BusError::Refused(name));
                }
                Err(e) => last = e.to_string(),
            }
        }
        Err(BusError::NoReply { attempts: self.retries + 1, timeouts, crc, wait_us: wait.as_micros() as u64, last })
    }

    /// Hardware Error Status (70), read after a status packet with the alert bit.
    fn hardware_error(&mut self) -> HardwareError {
        let params = [table::HARDWARE_ERROR_STATUS.to_le_bytes(), 1u16.to_le_bytes()].concat();
        // The reply to this read carries the alert bit too: take its data as is.
        let wait = self.attempt_wait(4, 1);
        let start = Instant::now();
        if self.send(self.id, instruction::READ, &params).is_err() {
            return HardwareError(0);
        }
        match self.bus.read_status_response_deadline(start + wait) {
            Ok(s) => HardwareError(s.parameters().first().copied().unwrap_or(0)),
            Err(_) => HardwareError(0),
        }
    }

    /// Read of `len` bytes at `address`.
    pub fn read(&mut self, kind: Kind, address: u16, len: u16) -> Result<Vec<u8>, BusError> {
        let params = [address.to_le_bytes(), len.to_le_bytes()].concat();
        let mut reply = self.transact(kind, instruction::READ, &params, len as usize)?;
        if reply.len() > len as usize {
            // Byte stuffing that dynamixel2 0.9.1 left in (a run of three or more FF before
            // FD, e.g. velocity −1 before a position whose low byte is FD).
            reply = crate::packet::unstuff(&reply);
        }
        if reply.len() != len as usize {
            return Err(BusError::Io(format!("asked {len} bytes at {address}, got {}", reply.len())));
        }
        Ok(reply)
    }

    /// Write of `data` at `address`.
    pub fn write(&mut self, kind: Kind, address: u16, data: &[u8]) -> Result<(), BusError> {
        let mut params = address.to_le_bytes().to_vec();
        params.extend_from_slice(data);
        self.transact(kind, instruction::WRITE, &params, 0).map(|_| ())
    }

    /// Ping: the Model Number.
    pub fn ping(&mut self) -> Result<u16, BusError> {
        let reply = self.transact(Kind::Other, instruction::PING, &[], 3)?;
        Ok(u16::from_le_bytes([reply.first().copied().unwrap_or(0), reply.get(1).copied().unwrap_or(0)]))
    }

    /// The one value at `address` as a byte.
    pub fn read_u8(&mut self, address: u16) -> Result<u8, BusError> {
        Ok(self.read(Kind::Other, address, 1)?[0])
    }
}

/// Whether a status error byte carries the alert bit.
pub fn has_alert(error: u8) -> bool {
    error & ALERT != 0
}

/// One servo's part of a Sync Read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SyncReply {
    /// The data asked for.
    Data(Vec<u8>),
    /// The data, with the alert bit set: the servo has a hardware error.
    Alert(Vec<u8>),
    /// No valid status from it within the retry budget (why, in words).
    Missing(String),
}

/// The bus traffic one Sync Read or Sync Write made, for the per-joint statistics.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SyncTraffic {
    /// Instruction packets written (the first and the retries).
    pub packets_written: u64,
    pub bytes_written: u64,
    pub retries: u64,
    /// Attempts that ended with a servo's status missing.
    pub timeouts: u64,
    pub crc_errors: u64,
    /// Per id: status packets read and their bytes.
    pub read_by_id: Vec<(u8, u64)>,
}

impl Servo {
    /// The bus's baud rate, bit/s.
    pub fn baud(&self) -> u32 {
        self.baud
    }

    /// One Sync Read of `len` bytes at `address` from every id in `ids`: one instruction
    /// packet, then one status packet from each servo, in the order named. The ids whose
    /// status did not come (a timeout, a corrupted packet) are asked again in one more
    /// Sync Read, within the retry budget. Each attempt waits the transfer time of the
    /// instruction and of every status asked, their Return Delay Times, and
    /// `reply_timeout_ms` once.
    pub fn sync_read(&mut self, ids: &[u8], address: u16, len: u16) -> (Vec<(u8, SyncReply)>, SyncTraffic) {
        let mut traffic = SyncTraffic::default();
        let mut pending: Vec<u8> = ids.to_vec();
        let mut got: Vec<(u8, SyncReply)> = Vec::with_capacity(ids.len());
        let mut last = String::from("no attempt");
        for attempt in 0..=self.retries {
            if pending.is_empty() {
                break;
            }
            if attempt > 0 {
                traffic.retries += 1;
                self.stats.counts.retries += 1;
            }
            let mut params = [address.to_le_bytes(), len.to_le_bytes()].concat();
            params.extend_from_slice(&pending);
            let each = transfer_time(status_bytes(len as usize), self.baud) + self.return_delay;
            let wait = transfer_time(instruction_bytes(params.len()), self.baud)
                + each * pending.len() as u32
                + self.reply_timeout;
            let start = Instant::now();
            if let Err(e) = self.send(0xFE, instruction::SYNC_READ, &params) {
                last = format!("writing to the bus: {e}");
                break;
            }
            traffic.packets_written += 1;
            traffic.bytes_written += instruction_bytes(params.len());
            self.stats.counts.packets_written += 1;
            self.stats.counts.bytes_written += instruction_bytes(params.len());
            if let Some(why) = self.take_statuses(&mut pending, &mut got, len, start + wait, &mut traffic) {
                last = why;
            }
            let _ = self.stats.round_trip_us.record(start.elapsed().as_micros().max(1) as u64);
        }
        if pending.is_empty() {
            self.stats.counts.state_reads += 1;
        }
        got.extend(pending.into_iter().map(|id| (id, SyncReply::Missing(last.clone()))));
        (got, traffic)
    }

    /// The status packets of one Sync Read attempt, until `deadline`: each from a pending
    /// id with the data asked goes from `pending` to `got`. Returns why the last one that
    /// did not was not taken.
    fn take_statuses(
        &mut self,
        pending: &mut Vec<u8>,
        got: &mut Vec<(u8, SyncReply)>,
        len: u16,
        deadline: Instant,
        traffic: &mut SyncTraffic,
    ) -> Option<String> {
        let mut last = None;
        for _ in 0..pending.len() {
            match self.bus.read_status_response_deadline(deadline) {
                Ok(status) => {
                    let id = status.packet_id();
                    let (alert, mut data) = (status.alert(), status.parameters().to_vec());
                    self.stats.counts.packets_read += 1;
                    self.stats.counts.bytes_read += status_bytes(data.len());
                    traffic.read_by_id.push((id, status_bytes(data.len())));
                    let Some(at) = pending.iter().position(|p| *p == id) else { continue };
                    if data.len() > len as usize {
                        data = crate::packet::unstuff(&data);
                    }
                    if data.len() != len as usize {
                        last = Some(format!("id {id}: {} bytes where {len} were asked", data.len()));
                        continue;
                    }
                    pending.remove(at);
                    got.push((id, if alert { SyncReply::Alert(data) } else { SyncReply::Data(data) }));
                }
                Err(ReadError::Io(e)) if e.kind() == std::io::ErrorKind::TimedOut => {
                    traffic.timeouts += 1;
                    self.stats.counts.timeouts += 1;
                    return Some("timed out".to_owned());
                }
                Err(ReadError::InvalidMessage(InvalidMessage::InvalidChecksum(e))) => {
                    traffic.crc_errors += 1;
                    self.stats.counts.packets_read += 1;
                    self.stats.counts.crc_errors += 1;
                    last = Some(format!("CRC error ({e})"));
                }
                Err(e) => {
                    // A status error names no request of ours (a Sync Read is not refused
                    // per servo): counted, and its servo asked again.
                    self.stats.counts.status_errors += 1;
                    last = Some(e.to_string());
                }
            }
        }
        last
    }

    /// One Sync Write of each `(id, data)` at `address` (every `data` as long as the
    /// first): one instruction packet, no status.
    pub fn sync_write(&mut self, address: u16, items: &[(u8, Vec<u8>)]) -> Result<SyncTraffic, BusError> {
        let len = items.first().map_or(0, |(_, d)| d.len());
        let mut params = [address.to_le_bytes(), (len as u16).to_le_bytes()].concat();
        for (id, data) in items {
            params.push(*id);
            params.extend_from_slice(data);
        }
        self.send(0xFE, instruction::SYNC_WRITE, &params)
            .map_err(|e| BusError::Io(format!("writing to the bus: {e}")))?;
        let bytes = instruction_bytes(params.len());
        self.stats.counts.packets_written += 1;
        self.stats.counts.bytes_written += bytes;
        self.stats.counts.goal_writes += 1;
        Ok(SyncTraffic { packets_written: 1, bytes_written: bytes, ..SyncTraffic::default() })
    }

    /// `ask` of servo `id` on this bus, then back to the servo this one addresses.
    fn of_servo<T>(&mut self, id: u8, ask: impl FnOnce(&mut Self) -> T) -> T {
        let keep = std::mem::replace(&mut self.id, id);
        let answer = ask(self);
        self.id = keep;
        answer
    }

    /// Whether servo `id`'s Bus Watchdog has stopped it (it reads −1).
    pub fn watchdog_fired(&mut self, id: u8) -> Result<bool, BusError> {
        Ok(self.of_servo(id, |s| s.read_u8(table::BUS_WATCHDOG))? == table::WATCHDOG_FIRED)
    }

    /// The Hardware Error Status of servo `id` (after its status carried the alert bit).
    pub fn hardware_error_of(&mut self, id: u8) -> HardwareError {
        self.of_servo(id, Self::hardware_error)
    }
}

/// Bytes on the wire of one Sync Read of `len` bytes from `n` servos: the instruction
/// (address, length, n ids) and n status packets, before stuffing.
pub fn sync_read_bytes(n: usize, len: usize) -> u64 {
    instruction_bytes(4 + n) + n as u64 * status_bytes(len)
}

/// Bytes on the wire of one Sync Write of `len` bytes to `n` servos.
pub fn sync_write_bytes(n: usize, len: usize) -> u64 {
    instruction_bytes(4 + n * (1 + len))
}

/// How long `bytes` take on the wire at `baud` (8N1: 10 bits a byte), µs.
pub fn wire_us(bytes: u64, baud: u32) -> f64 {
    bytes as f64 * 10.0 * 1e6 / f64::from(baud.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stall_before_the_last_packet_is_still_the_silence_a_read_takes() {
        let t0 = Instant::now();
        let ms = |n| t0 + Duration::from_millis(n);
        let mut s = Silence::default();
        assert_eq!(s.take(ms(0)), None, "no packet yet");
        s.sent(ms(0));
        s.sent(ms(1));
        // The host stalls 300 ms, then writes (a Sync Write) before it reads.
        s.sent(ms(301));
        assert_eq!(s.take(ms(302)), Some(Duration::from_millis(300)));
        // Taken: the next read sees only what came after (the gap from 301 to 303 ms).
        s.sent(ms(303));
        assert_eq!(s.take(ms(304)), Some(Duration::from_millis(2)));
        // A silence still going on is the one since the last packet.
        assert_eq!(s.take(ms(404)), Some(Duration::from_millis(101)));
    }
}
