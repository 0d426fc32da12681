//! `trigger`: the event gate. Reads ψ every tick, sends a new torque to the actuator only
//! when the rule fires: the actuation traffic it does not send is the saving.

use anyhow::Context;
use clap::Parser;
use protocol::cli::StackArgs;
use protocol::messages::{monotonic_ns, ControllerCommand, GateActuation, FLAG_END, FLAG_LAST_TICK};
use protocol::services::{self, LoopEnd, Stack, EVENT_LAST_TICK_DONE, EVENT_NEW_SAMPLE, EVENT_TICK_DONE};
use protocol::Clock;
use trigger::Gate;

fn main() {
    let args = Args::parse();
    protocol::cli::exit("trigger", run(&args));
}

fn run(args: &Args) -> anyhow::Result<LoopEnd> {
    let scenario = args.stack.scenario()?;
    let clock = args.stack.clock;
    let stack = Stack::join(&args.stack.domain, "trigger", clock)?;
    let ports = stack.ports()?;
    let command_sub = ports
        .command
        .subscriber_builder()
        .buffer_size(services::LOOP_READER_BUFFER)
        .create()
        .context("subscribing to arm/controller/command")?;
    let command_listener =
        ports.command_notify.listener_builder().create().context("listening to arm/controller/command")?;
    let actuation_pub =
        ports.actuation.publisher_builder().create().context("creating the arm/gate/actuation publisher")?;
    let actuation_notifier = ports
        .actuation_notify
        .notifier_builder()
        .default_event_id(EVENT_NEW_SAMPLE)
        .create()
        .context("creating the arm/gate/actuation notifier")?;
    let tick_done = ports.tick_done.notifier_builder().create().context("creating the arm/gate/tick-done notifier")?;

    let mut gate = Gate::new(&scenario);
    let send = |a: GateActuation| -> anyhow::Result<()> {
        let sample = actuation_pub.loan_uninit().context("loaning an arm/gate/actuation sample")?;
        sample
            .write_payload(GateActuation { publish_ns: monotonic_ns(), ..a })
            .send()
            .context("sending arm/gate/actuation")?;
        actuation_notifier.notify().context("notifying arm/gate/actuation")?;
        Ok(())
    };
    let mut handle = |c: &ControllerCommand| -> anyhow::Result<bool> {
        if c.flags & FLAG_END != 0 {
            send(GateActuation {
                seq: gate.events(),
                tick: c.tick,
                t_s: c.t_s,
                flags: FLAG_END,
                ..Default::default()
            })?;
            return Ok(true);
        }
        let d = gate.decide(c.psi_nm);
        if d.event {
            let index = gate.events() - 1;
            send(GateActuation {
                seq: index,
                tick: c.tick,
                t_s: c.t_s,
                u_nm: d.u_nm,
                event_index: index,
                state_publish_ns: c.state_publish_ns,
                publish_ns: 0,
                flags: c.flags & FLAG_LAST_TICK,
                _reserved: 0,
            })?;
        }
        // Simulation infrastructure, not control traffic: lets the stepped plant go on,
        // and tells a realtime plant the last tick's actuation (if any) is out.
        if c.flags & FLAG_LAST_TICK != 0 {
            tick_done.notify_with_custom_event_id(EVENT_LAST_TICK_DONE).context("notifying arm/gate/tick-done")?;
        } else if clock == Clock::Stepped {
            tick_done.notify_with_custom_event_id(EVENT_TICK_DONE).context("notifying arm/gate/tick-done")?;
        }
        Ok(false)
    };

    services::react(&[&command_listener], None, || -> anyhow::Result<bool> {
        while let Some(sample) = command_sub.receive().context("receiving arm/controller/command")? {
            if handle(&sample)? {
                return Ok(true);
            }
        }
        Ok(false)
    })
}

/// The event-trigger gate (eq. 34–35, fixed, periodic) as a stack process.
///
/// Reads ψ on arm/controller/command and publishes arm/gate/actuation only on events.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[command(flatten)]
    stack: StackArgs,
}
