//! What zstd costs the monitor: the messages of a recorded `run.mcap` written again
//! uncompressed, with the monitor's own options (`records::mcap_options`, zstd level 1)
//! and at zstd's default level 3, each on one thread as the monitor's record writer does,
//! timing each and printing the file sizes and the writer's CPU share of a run.
//!
//! `cargo run --release -p monitor --example mcap_cost -- out/<run>/run.mcap`

use std::collections::BTreeMap;
use std::io::Cursor;
use std::time::Instant;

fn write(messages: &[mcap::Message], options: mcap::WriteOptions) -> anyhow::Result<(usize, f64)> {
    let start = Instant::now();
    let mut w = options.create(Cursor::new(Vec::new()))?;
    let mut channels = BTreeMap::new();
    for m in messages {
        let id = match channels.get(&m.channel.id) {
            Some(id) => *id,
            None => {
                let schema = m.channel.schema.as_ref();
                let schema_id = match schema {
                    Some(s) => w.add_schema(&s.name, &s.encoding, &s.data)?,
                    None => 0,
                };
                let id = w.add_channel(schema_id, &m.channel.topic, &m.channel.message_encoding, &BTreeMap::new())?;
                channels.insert(m.channel.id, id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, &m.data)?;
    }
    w.finish()?;
    let seconds = start.elapsed().as_secs_f64();
    let bytes = w.into_inner().into_inner().len();
    Ok((bytes, seconds))
}

fn main() -> anyhow::Result<()> {
    let path = std::env::args().nth(1).ok_or_else(|| anyhow::anyhow!("usage: mcap_cost RUN.mcap"))?;
    let bytes = std::fs::read(&path)?;
    let messages: Vec<mcap::Message> = mcap::MessageStream::new(&bytes)?.collect::<Result<_, _>>()?;
    let run_s = messages.iter().map(|m| m.log_time).max().unwrap_or(0) as f64 / 1e9;
    println!("{path}: {} messages, {run_s:.1} s of run", messages.len());
    let ours = monitor::records::mcap_options;
    let (plain, t_plain) = write(&messages, ours().compression(None))?;
    let (zstd, t_zstd) = write(&messages, ours())?;
    let (zstd3, t_zstd3) = write(&messages, ours().compression_level(3))?;
    for (label, size, t) in
        [("uncompressed", plain, t_plain), ("zstd level 1", zstd, t_zstd), ("zstd level 3", zstd3, t_zstd3)]
    {
        println!(
            "{label:<13} {:>9.2} MB  written in {:>6.1} ms = {:.2} % of one CPU over the run",
            size as f64 / 1e6,
            t * 1e3,
            100.0 * t / run_s.max(1e-9)
        );
    }
    println!("zstd / uncompressed: {:.1} % of the size", 100.0 * zstd as f64 / plain as f64);
    Ok(())
}
