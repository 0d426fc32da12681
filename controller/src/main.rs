//! `controller`: reads the plant state, runs one step of the law per tick, publishes ψ.

use anyhow::Context;
use clap::Parser;
use controller::Controller;
use protocol::cli::StackArgs;
use protocol::messages::{monotonic_ns, ControllerCommand, PlantState, FLAG_END, FLAG_LAST_TICK};
use protocol::services::{self, LoopEnd, Stack, EVENT_NEW_SAMPLE};

fn main() {
    let args = Args::parse();
    protocol::cli::exit("controller", run(&args));
}

/// Runs until the plant's end marker or a termination signal.
fn run(args: &Args) -> anyhow::Result<LoopEnd> {
    let scenario = args.stack.scenario()?;
    let stack = Stack::join(&args.stack.domain, "controller", args.stack.clock)?;
    let ports = stack.ports()?;
    let state_sub = ports
        .state
        .subscriber_builder()
        .buffer_size(services::LOOP_READER_BUFFER)
        .create()
        .context("subscribing to arm/plant/state")?;
    let state_listener = ports.state_notify.listener_builder().create().context("listening to arm/plant/state")?;
    let command_pub =
        ports.command.publisher_builder().create().context("creating the arm/controller/command publisher")?;
    let command_notifier = ports
        .command_notify
        .notifier_builder()
        .default_event_id(EVENT_NEW_SAMPLE)
        .create()
        .context("creating the arm/controller/command notifier")?;

    let mut law = Controller::new(&scenario);
    let mut seq = 0u64;
    let mut handle = |s: &PlantState| -> anyhow::Result<bool> {
        let command = if s.flags & FLAG_END != 0 {
            // The end marker answers with θ̂ after the last update and the data count.
            ControllerCommand {
                seq,
                tick: s.tick,
                t_s: s.t_s,
                theta_hat: law.theta_hat(),
                flags: FLAG_END,
                ..Default::default()
            }
        } else {
            let o = law.step(s.t_s, s.q_rad, s.q_dot_rad_s);
            ControllerCommand {
                seq,
                tick: s.tick,
                t_s: s.t_s,
                psi_nm: o.psi_nm,
                z1_rad: o.z1_rad,
                z2_rad_s: o.z2_rad_s,
                alpha1_rad_s: o.alpha1_rad_s,
                theta_hat: o.theta_hat,
                yd_rad: o.yd_rad,
                yd_dot_rad_s: o.yd_dot_rad_s,
                state_publish_ns: s.publish_ns,
                publish_ns: 0,
                flags: s.flags & FLAG_LAST_TICK,
                _reserved: 0,
            }
        };
        let sample = command_pub.loan_uninit().context("loaning an arm/controller/command sample")?;
        sample
            .write_payload(ControllerCommand { publish_ns: monotonic_ns(), ..command })
            .send()
            .context("sending arm/controller/command")?;
        command_notifier.notify().context("notifying arm/controller/command")?;
        if command.flags & FLAG_END != 0 {
            return Ok(true);
        }
        seq += 1;
        Ok(false)
    };

    let end = services::react(&[&state_listener], None, || -> anyhow::Result<bool> {
        while let Some(sample) = state_sub.receive().context("receiving arm/plant/state")? {
            if handle(&sample)? {
                return Ok(true);
            }
        }
        Ok(false)
    })?;
    Ok(end)
}

/// The predefined-time adaptive neural controller (eq. 10–33) as a stack process.
///
/// Reads arm/plant/state, publishes ψ and the law's intermediate values on
/// arm/controller/command, one command per state.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[command(flatten)]
    stack: StackArgs,
}
