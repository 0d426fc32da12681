//! The `report` and `sweep` binaries end to end: records, figures and the sweep's front.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

/// Decodes a PNG: (width, height, number of distinct colours seen, up to 3).
fn png_info(path: &Path) -> (u32, u32, usize) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let decoder = png::Decoder::new(std::io::BufReader::new(file));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let bpp = info.line_size / info.width as usize;
    let mut colours = std::collections::HashSet::new();
    for px in buf[..info.buffer_size()].chunks(bpp) {
        colours.insert(px.to_vec());
        if colours.len() > 2 {
            break;
        }
    }
    (info.width, info.height, colours.len())
}

fn mcap_counts(path: &Path) -> BTreeMap<String, u64> {
    let bytes = std::fs::read(path).unwrap();
    let mut counts = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        // The samples: their bytes under a ROS 1 schema that names them all.
        if m.channel.message_encoding == monitor::records::ros1::ENCODING {
            monitor::records::ros1::decode_message(&m).unwrap();
            *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
            continue;
        }
        assert_eq!(m.channel.message_encoding, "json");
        assert_eq!(m.channel.schema.as_ref().unwrap().encoding, "jsonschema");
        let _: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
    }
    counts
}

#[test]
fn report_writes_figures_records_and_the_comparison() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_arm-report"))
        .args(["--duration", "13", "--out"])
        .arg(dir.path())
        .arg("--config-dir")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../config"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let md = std::fs::read_to_string(dir.path().join("REPORT.md")).unwrap();
    for needle in [
        "| events, Tc = 3 s, relative threshold | 986 |",
        "| saving vs 500 Hz, fixed | 84.18 % |",
        "fig9_fixed_vs_relative.png",
    ] {
        assert!(md.contains(needle), "REPORT.md lacks {needle:?}");
    }
    for fig in [
        "fig3_z1",
        "fig3_z1_zoom",
        "fig4_position",
        "fig5_velocity",
        "fig6_control",
        "fig7_theta",
        "fig8_intervals",
        "fig9_fixed_vs_relative",
        "fig10_cumulative_events",
    ] {
        let (w, h, colours) = png_info(&dir.path().join(format!("{fig}.png")));
        assert_eq!((w, h), report::chart::SIZE, "{fig}");
        assert!(colours > 1, "{fig}.png is a single colour");
        let svg = std::fs::read_to_string(dir.path().join(format!("{fig}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("</svg>"), "{fig}.svg");
        assert!(md.contains(&format!("({fig}.png)")), "REPORT.md does not show {fig}");
    }
    for run in ["tc3", "tc6", "fixed", "periodic"] {
        let d = dir.path().join(run);
        let summary: monitor::Summary =
            serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary.ticks, 13_000);
        let counts = mcap_counts(&d.join("run.mcap"));
        assert_eq!(counts.len(), 4, "{run}: channels {counts:?}");
        assert_eq!(counts["arm/plant/state"], summary.ticks);
        assert_eq!(counts["arm/controller/command"], summary.ticks);
        assert_eq!(counts["arm/gate/actuation"], summary.events);
        assert_eq!(counts["arm/records/events"], summary.events);
        let events = csv::Reader::from_path(d.join("events.csv")).unwrap().records().count() as u64;
        assert_eq!(events, summary.events, "{run}: events.csv rows");
        let trace = csv::Reader::from_path(d.join("trace.csv")).unwrap().records().count() as u64;
        assert_eq!(trace, summary.ticks, "{run}: trace.csv rows");
    }
}

#[test]
fn sweep_writes_one_row_per_point_and_a_non_dominated_front() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_arm-sweep"))
        .args(["--param", "nu=0.1:0.4:4", "--param", "r1=0.25,1.0", "--duration", "8", "--out"])
        .arg(dir.path())
        .arg("--config")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/paper-tc3.toml"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut r = csv::Reader::from_path(dir.path().join("sweep.csv")).unwrap();
    let headers = r.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name}"));
    let (ev, rms, front, base) = (col("events"), col("rms_after_2tc_deg"), col("on_front"), col("is_base"));
    let rows: Vec<csv::StringRecord> = r.records().map(|x| x.unwrap()).collect();
    // 4 × 2 grid points, plus the paper's own point (ν = 0.2, r1 = 0.5), which is not on the grid.
    assert_eq!(rows.len(), 9);
    assert_eq!(rows.iter().filter(|x| &x[base] == "1").count(), 1);
    let pts: Vec<(f64, f64, bool)> =
        rows.iter().map(|x| (x[ev].parse().unwrap(), x[rms].parse().unwrap(), &x[front] == "1")).collect();
    let dominates = |a: (f64, f64, bool), b: (f64, f64, bool)| a.0 <= b.0 && a.1 <= b.1 && (a.0 < b.0 || a.1 < b.1);
    assert!(pts.iter().any(|p| p.2));
    for &p in pts.iter().filter(|p| p.2) {
        assert!(pts.iter().all(|&q| !dominates(q, p)), "front point {p:?} is dominated");
    }
    for &p in pts.iter().filter(|p| !p.2) {
        assert!(pts.iter().any(|&q| dominates(q, p)), "{p:?} is off the front but not dominated");
    }
    let (w, h, colours) = png_info(&dir.path().join("sweep.png"));
    assert_eq!((w, h), report::chart::SIZE);
    assert!(colours > 1);
}

#[test]
fn sweep_rejects_a_bad_point_with_the_rule() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_arm-sweep"))
        .args(["--param", "nu=0.5,1.2", "--out"])
        .arg(dir.path())
        .arg("--config")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/paper-tc3.toml"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nu=1.2") && err.contains("0 < ν < 1"), "{err}");
}
