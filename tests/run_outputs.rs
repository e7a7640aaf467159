//! What a person looks at in a run folder: `run.mcap` holds exactly the run's samples, and
//! `figure.png` / `sweep.png` are real pictures.

mod common;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use common::{binary, repo_file, run, text};
use neuroadaptive::run::figure::{RUN_FIGURE_SIZE, SWEEP_FIGURE_SIZE};

/// Runs `sim` with `args` into `dir/name` and returns that folder.
fn sim(dir: &Path, name: &str, args: &[&str]) -> PathBuf {
    let out = dir.join(name);
    let output = run(binary("sim").args(args).arg("--out").arg(&out));
    assert!(output.status.success(), "{}", text(&output.stderr));
    assert!(
        !text(&output.stderr).contains("ETA"),
        "no progress bar when stderr is not a terminal"
    );
    out
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `trace.csv` as one map column -> value per row (`NaN` parses as NaN).
fn trace(dir: &Path) -> Vec<HashMap<String, f64>> {
    let text = String::from_utf8(read(&dir.join("trace.csv"))).expect("UTF-8");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    lines
        .map(|line| {
            header
                .iter()
                .zip(line.split(','))
                .map(|(name, cell)| (name.to_string(), cell.parse().expect("a number")))
                .collect()
        })
        .collect()
}

struct Logged {
    topic: String,
    schema_name: String,
    schema_encoding: String,
    message_encoding: String,
    log_time: u64,
    publish_time: u64,
    json: serde_json::Value,
}

fn mcap_messages(dir: &Path) -> Vec<Logged> {
    let bytes = read(&dir.join("run.mcap"));
    mcap::MessageStream::new(&bytes)
        .expect("an MCAP file")
        .map(|message| {
            let message = message.expect("a readable message");
            let schema = message
                .channel
                .schema
                .as_ref()
                .expect("every channel has a schema");
            Logged {
                topic: message.channel.topic.clone(),
                schema_name: schema.name.clone(),
                schema_encoding: schema.encoding.clone(),
                message_encoding: message.channel.message_encoding.clone(),
                log_time: message.log_time,
                publish_time: message.publish_time,
                json: serde_json::from_slice(&message.data).expect("a JSON message"),
            }
        })
        .collect()
}

/// A JSON field equals a trace value bit for bit (a NaN is written as null).
fn assert_same(json: &serde_json::Value, expected: f64, what: &str) {
    if expected.is_nan() {
        assert!(json.is_null(), "{what}: {json} should be null (NaN)");
    } else {
        let got = json
            .as_f64()
            .unwrap_or_else(|| panic!("{what}: {json} is not a number"));
        assert_eq!(
            got.to_bits(),
            expected.to_bits(),
            "{what}: {got} != {expected}"
        );
    }
}

/// `json[name]` is Foxglove's `{sec, nsec}` of `ns`, each part exact in JavaScript (< 2^53),
/// and `json[name_ns]` the same instant as an integer.
fn assert_exact_stamp(json: &serde_json::Value, name: &str, ns: u64) {
    const JS_EXACT: u64 = 1 << 53;
    let (sec, nsec) = (&json[name]["sec"], &json[name]["nsec"]);
    let (sec, nsec) = (
        sec.as_u64()
            .unwrap_or_else(|| panic!("{name}.sec in {json}")),
        nsec.as_u64()
            .unwrap_or_else(|| panic!("{name}.nsec in {json}")),
    );
    assert!(sec < JS_EXACT && nsec < 1_000_000_000, "{json}");
    assert_eq!(sec * 1_000_000_000 + nsec, ns, "{name} of {json}");
    assert_eq!(json[format!("{name}_ns")].as_u64(), Some(ns), "{json}");
}

/// Stamps past 2^53 ns (CLOCK_MONOTONIC after about 104 days of uptime) come back exactly as
/// `{sec, nsec}`; as a bare JSON number a JavaScript tool would round them.
#[test]
fn run_mcap_stamps_are_exact_past_two_to_the_53() {
    use neuroadaptive::run::mcap_log::{McapLog, Stamps};
    use neuroadaptive::wire::samples::{Pose, RunState, Status};
    let dir = tempfile::tempdir().unwrap();
    let scenario = neuroadaptive::config::Scenario::load(&repo_file("configs/paper.toml")).unwrap();
    let far = (1u64 << 53) + 987_654_321;
    assert_ne!(far as f64 as u64, far, "a double cannot hold this stamp");
    let mut log = McapLog::create(
        &dir.path().join("run.mcap"),
        &scenario,
        0,
        Stamps::Monotonic,
    )
    .unwrap();
    log.write(&Pose {
        tick: 1,
        stamp_ns: far,
        ..Pose::default()
    })
    .unwrap();
    log.write(&Status {
        tick: 1,
        stamp_ns: far + 3,
        pose_stamp_ns: far,
        ..Status::default()
    })
    .unwrap();
    log.write(&RunState {
        stamp_ns: u64::MAX,
        ..RunState::default()
    })
    .unwrap();
    log.finish().unwrap();
    let messages = mcap_messages(dir.path());
    let times: Vec<u64> = messages.iter().map(|m| m.log_time).collect();
    assert_eq!(times, [far, far + 3, u64::MAX]);
    for m in &messages {
        assert_exact_stamp(&m.json, "stamp", m.log_time);
    }
    assert_exact_stamp(&messages[1].json, "pose_stamp", far);
}

/// Every row of trace.csv is in run.mcap as one message per channel, with the same numbers.
fn assert_mcap_matches_trace(dir: &Path, final_state: &str) {
    let rows = trace(dir);
    let messages = mcap_messages(dir);
    let mut by_topic: BTreeMap<&str, Vec<&Logged>> = BTreeMap::new();
    for m in &messages {
        assert_eq!(m.schema_encoding, "jsonschema");
        assert_eq!(m.message_encoding, "json");
        assert_eq!(m.log_time, m.publish_time);
        assert_exact_stamp(&m.json, "stamp", m.log_time);
        by_topic.entry(m.topic.as_str()).or_default().push(m);
    }
    let counts: BTreeMap<&str, usize> = by_topic.iter().map(|(t, m)| (*t, m.len())).collect();
    let n = rows.len();
    assert_eq!(
        counts,
        BTreeMap::from([
            ("/applied", n),
            ("/command", n),
            ("/pose", n),
            ("/reference", n),
            ("/run_state", 2),
            ("/status", n)
        ])
    );
    let columns: [(&str, &[(&str, &str)]); 5] = [
        ("/pose", &[("x", "x"), ("y", "y"), ("theta", "theta")]),
        (
            "/reference",
            &[
                ("x", "x_r"),
                ("y", "y_r"),
                ("theta", "theta_r"),
                ("v", "v_r"),
                ("w", "w_r"),
            ],
        ),
        (
            "/status",
            &[
                ("e1", "e1"),
                ("e2", "e2"),
                ("e3", "e3"),
                ("v", "v"),
                ("w", "w"),
                ("p_mean_diag", "p_mean_diag"),
            ],
        ),
        ("/command", &[("v", "v"), ("w", "w")]),
        ("/applied", &[("v", "v"), ("w", "w")]),
    ];
    for (topic, fields) in columns {
        let logged = &by_topic[topic];
        assert!(logged[0].schema_name.starts_with("neuroadaptive."));
        for (row, message) in rows.iter().zip(logged.iter()) {
            let tick = row["tick"];
            assert_eq!(
                message.json["tick"].as_f64(),
                Some(tick),
                "{topic}: ticks in order"
            );
            assert_eq!(
                message.log_time,
                (row["t"] * 1e9).round() as u64,
                "{topic} stamp"
            );
            for (field, column) in fields {
                let what = format!("{topic}.{field} at tick {tick}");
                assert_same(&message.json[*field], row[*column], &what);
            }
        }
    }
    let states: Vec<&str> = by_topic["/run_state"]
        .iter()
        .map(|m| m.json["state_name"].as_str().expect("a state name"))
        .collect();
    assert_eq!(states, ["running", final_state]);
}

#[test]
fn run_mcap_holds_every_sample_of_the_trace() {
    let dir = tempfile::tempdir().unwrap();
    let adaptive = sim(dir.path(), "adaptive", &["configs/paper.toml"]);
    assert_mcap_matches_trace(&adaptive, "finished");
    // The nominal controller diverges: a shorter run, and NaN estimator fields as null.
    let nominal = sim(dir.path(), "nominal", &["configs/nominal.toml"]);
    assert_mcap_matches_trace(&nominal, "diverged");
}

/// Decodes a PNG into (width, height, RGB bytes).
fn decode_png(path: &Path) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(std::io::Cursor::new(read(path)));
    let mut reader = decoder.read_info().expect("a PNG header");
    let mut pixels = vec![0; reader.output_buffer_size().expect("a sane size")];
    let info = reader.next_frame(&mut pixels).expect("PNG pixels");
    assert_eq!(info.color_type, png::ColorType::Rgb);
    pixels.truncate(info.buffer_size());
    (info.width, info.height, pixels)
}

/// The picture is not blank: many colours (curves, anti-aliased text), and dark text in its
/// top band (the title; text needs the embedded font, no system font is used).
fn assert_is_a_real_picture(path: &Path, size: (u32, u32)) {
    let (width, height, pixels) = decode_png(path);
    assert_eq!((width, height), size, "{}", path.display());
    let rgb: Vec<[u8; 3]> = pixels.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
    let distinct: std::collections::HashSet<&[u8; 3]> = rgb.iter().collect();
    assert!(distinct.len() > 200, "only {} colours", distinct.len());
    let title_band = &rgb[..(width * 50) as usize];
    let dark = title_band
        .iter()
        .filter(|p| p.iter().all(|c| *c < 90))
        .count();
    assert!(dark > 500, "no title text: {dark} dark pixels");
}

#[test]
fn figures_are_real_pictures_and_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let a = sim(dir.path(), "a", &["configs/paper.toml", "--seed", "5"]);
    assert_is_a_real_picture(&a.join("figure.png"), RUN_FIGURE_SIZE);
    let b = sim(dir.path(), "b", &["configs/paper.toml", "--seed", "5"]);
    for file in ["figure.png", "run.mcap"] {
        assert!(
            read(&a.join(file)) == read(&b.join(file)),
            "{file} differs for one seed"
        );
    }
    let nominal = sim(dir.path(), "nominal", &["configs/nominal.toml"]);
    assert_is_a_real_picture(&nominal.join("figure.png"), RUN_FIGURE_SIZE);
}

#[test]
fn a_sweep_draws_sweep_png_and_every_seed_gets_a_figure_and_a_log() {
    let dir = tempfile::tempdir().unwrap();
    let config = repo_file("configs/nominal.toml");
    let sweep = sim(
        dir.path(),
        "sweep",
        &[config.to_str().expect("a UTF-8 path"), "--seeds", "0-2"],
    );
    assert_is_a_real_picture(&sweep.join("sweep.png"), SWEEP_FIGURE_SIZE);
    for seed in 0..=2 {
        let folder = sweep.join(format!("seed-{seed}"));
        assert_is_a_real_picture(&folder.join("figure.png"), RUN_FIGURE_SIZE);
        assert_mcap_matches_trace(&folder, "diverged");
    }
}
