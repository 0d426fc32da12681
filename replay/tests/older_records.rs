//! Records written before the samples' ROS 1 channels (each sample's bytes on a raw
//! channel `raw/arm/…` without a schema, and a JSON copy of it on the service's topic)
//! read back as the same samples: a replay of an older run still works.

use std::borrow::Cow;
use std::path::Path;
use std::sync::Arc;

use monitor::records::{ros1, sample_channel, OLD_RAW_TOPICS, RAW_ENCODING, RUN_MCAP};
use replay::Recorded;

/// A 1 s run of the paper's scenario, recorded in-process into `dir`.
fn record(dir: &Path) {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/paper-tc3.toml");
    let scenario = runtime::cli::Overrides { duration: Some(1.0), ..Default::default() }.load(&config).unwrap();
    sim::run_recorded(&scenario, dir, |_| {}).unwrap();
}

/// `from`'s run.mcap written into `to` the older way: each sample's bytes on its old raw
/// channel, followed by its JSON copy on the service's topic; every other message as it
/// is. Returns how many samples moved.
fn write_the_older_way(from: &Path, to: &Path) -> usize {
    std::fs::create_dir_all(to).unwrap();
    for f in std::fs::read_dir(from).unwrap() {
        let f = f.unwrap();
        if f.file_type().unwrap().is_file() && f.file_name() != RUN_MCAP {
            std::fs::copy(f.path(), to.join(f.file_name())).unwrap();
        }
    }
    let bytes = std::fs::read(from.join(RUN_MCAP)).unwrap();
    let file = std::io::BufWriter::new(std::fs::File::create(to.join(RUN_MCAP)).unwrap());
    let mut out = monitor::records::mcap_options().create(file).unwrap();
    let mut ids = std::collections::HashMap::new();
    let mut moved = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let i = sample_channel(&m.channel.topic, &m.channel.message_encoding).filter(|&i| i < 3);
        let mut messages = vec![(m.channel.topic.clone(), m.channel.message_encoding.clone(), m.channel.schema.clone(), m.data.to_vec())];
        if let Some(i) = i {
            let json = serde_json::to_vec(&ros1::decode_message(&m).unwrap()).unwrap();
            let json_schema = mcap::Schema { id: 0, name: "json".into(), encoding: "jsonschema".into(), data: Cow::Owned(b"{}".to_vec()) };
            messages = vec![
                (OLD_RAW_TOPICS[i].to_owned(), RAW_ENCODING.to_owned(), None, m.data.to_vec()),
                (m.channel.topic.clone(), "json".to_owned(), Some(Arc::new(json_schema)), json),
            ];
            moved += 1;
        }
        for (topic, encoding, schema, data) in messages {
            let id = *ids.entry((topic.clone(), encoding.clone())).or_insert_with(|| {
                let schema_id = schema.map_or(0, |s| out.add_schema(&s.name, &s.encoding, &s.data).unwrap());
                out.add_channel(schema_id, &topic, &encoding, &Default::default()).unwrap()
            });
            let header = mcap::records::MessageHeader { channel_id: id, sequence: m.sequence, log_time: m.log_time, publish_time: m.publish_time };
            out.write_to_known_channel(&header, &data).unwrap();
        }
    }
    out.finish().unwrap();
    moved
}

#[test]
fn records_of_the_older_layout_read_back_as_the_same_samples() {
    let dir = tempfile::tempdir().unwrap();
    let (new, old) = (dir.path().join("new"), dir.path().join("old"));
    record(&new);
    let moved = write_the_older_way(&new, &old);
    let (a, b) = (Recorded::read(&new).unwrap(), Recorded::read(&old).unwrap());
    assert_eq!(a.states.len(), 1000);
    assert_eq!(moved, a.states.len() + a.commands.len() + a.actuations.len());
    assert_eq!(b.states, a.states);
    assert_eq!(b.commands, a.commands);
    assert_eq!(b.actuations, a.actuations);
    assert_eq!(b.manifest, a.manifest);
}
