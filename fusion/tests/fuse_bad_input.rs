//! Bad input to the fusion process (issue 7, "Tests: Bad input"): no landmark survey, marker
//! ids missing from the survey, a camera gap of several seconds, a LIDAR gap, a host
//! clock jump either way, and LIDAR data delivered late. Each case feeds one short simulated run through `FusionRun` and `RunDatabase`
//! the way `truthcart fuse --run` does (the LIDAR capture and the frame store merged by host
//! time, the database flushed as it goes), with the input damaged on the way in. Every case
//! checks that the run completes, that the database opens and still holds every row written
//! before the damage, exactly as it was, and that the damage is recorded in `gaps`.
//!
//! Where a case's damage should not move the geo-tags (a clock step, late delivery) or only
//! a little (a LIDAR gap), they are compared with the undamaged run's, also fused once.
//!
//! The simulated run is generated once per test binary (it takes tens of seconds) into
//! cargo's per-target scratch directory; each case writes its database into its own
//! temporary directory.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use config::markers::{RangeMethod, UnknownIds};
use config::Config;
use fusion::database::{Database, GapKind, GapRow, KeyframeRow, Source, TaggedFrame};
use fusion::fuse::graph::KeyframeOutcome;
use fusion::fuse::setup::setup_from_config;
use fusion::fuse::store::RunDatabase;
use fusion::fuse::{FusionRun, Tag};
use hal::ladybug::SENSORS;
use hal::pcap::PcapFile;
use hal::record::frame_store::FrameStore;
use hal::record::RunDir;
use hal::velodyne::{Calibration, DATA_PORT};
use sim::{write_run, SimRunConfig, World};

/// Simulated seconds: long enough for a few markers to pass s1 and for a problem in the
/// middle to have data on both sides.
const RUN_S: f64 = 26.0;
/// Camera image size per sensor: a quarter of the reduced 808x616, enough for the markers.
const WIDTH: u32 = 404;
const HEIGHT: u32 = 308;
/// Inputs between two database flushes (by count, not wall time, so every case is the same
/// sequence of writes on any machine).
const FLUSH_EVERY: usize = 4000;
const NS_PER_S: f64 = 1e9;

/// The simulated run and the cart configuration to fuse it with.
struct Fixture {
    run_dir: PathBuf,
    config: Config,
    /// The first host stamp of the run (LIDAR or camera), ns.
    t0_host_ns: u64,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let run_dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("fuse_bad_input_run");
        // Always regenerated: a run left by an older simulator must not be tested.
        if run_dir.exists() {
            std::fs::remove_dir_all(&run_dir).expect("removing the previous simulated run");
        }
        let mut sim = SimRunConfig::with_seed(7);
        sim.trajectory.loops = 1;
        sim.seconds = Some(RUN_S);
        // The snapshot `truthcart sim run` writes (its run.toml), at the reduced resolution.
        let mut cart = Config::default();
        rig::scale_camera(&mut cart.camera, WIDTH, HEIGHT);
        cart.camera.backend = config::CameraBackend::Simulator;
        cart.lidar.expected_rpm = sim.lidar.rpm.round() as u32;
        let snapshot = cart.to_toml().expect("config snapshot");
        let head = rig::head_model(&cart.camera, WIDTH, HEIGHT);
        write_run(
            &run_dir,
            &World::thesis_hallway(),
            &Calibration::builtin_hdl64e_s2(),
            &sim,
            &snapshot,
            Some(&head),
        )
        .expect("simulating the run");
        let dir = RunDir::new(&run_dir);
        let mut config = Config::load(dir.run_toml()).expect("loading the run's run.toml");
        // As the demo fuses a simulated run: its survey, PnP ranges (the area model is the
        // thesis camera's), and the noise the simulator models.
        config.markers.landmarks = Some(dir.truth().survey_csv());
        config.markers.range_method = RangeMethod::Pnp;
        config.noise.landmark_prior_sigma_m = sim::truth::SURVEY_SIGMA_M;
        config.noise.bearing_sigma_deg = 0.2;
        config.noise.pnp_range_sigma_m = 0.01;
        let pcap = PcapFile::open(dir.lidar_pcap()).expect("the simulated lidar.pcap");
        let first_datagram = pcap
            .datagrams(Some(DATA_PORT))
            .expect("reading lidar.pcap")
            .next()
            .map(|g| g.t_ns);
        let store = FrameStore::open(&run_dir.join("camera")).expect("the simulated frames");
        let first_frame = store.meta(0).map(|m| m.t_host_ns);
        let t0_host_ns = first_datagram
            .into_iter()
            .chain(first_frame)
            .min()
            .expect("the simulated run has data");
        Fixture {
            run_dir,
            config,
            t0_host_ns,
        }
    })
}

impl Fixture {
    /// Host time `s` seconds into the run, ns.
    fn at(&self, s: f64) -> u64 {
        self.t0_host_ns + (s * NS_PER_S) as u64
    }
}

/// How the input is damaged on its way into the run (times in seconds from the run's first
/// host stamp, on the undamaged timeline).
#[derive(Debug, Clone, Copy)]
enum Damage {
    None,
    /// Camera frames in `[from_s, to_s)` never arrive.
    DropFrames {
        from_s: f64,
        to_s: f64,
    },
    /// LIDAR datagrams in `[from_s, to_s)` never arrive.
    DropDatagrams {
        from_s: f64,
        to_s: f64,
    },
    /// From `from_s` on, the host stamps of both sensors are off by `by_s` (a host clock
    /// stepped by NTP or by hand).
    ShiftHostStamps {
        from_s: f64,
        by_s: f64,
    },
    /// LIDAR datagrams of `[from_s, from_s + by_s)` reach the host only at its end, all at
    /// once (a stalled sender or receive path): late, not lost, and no clock step.
    DelayDatagrams {
        from_s: f64,
        by_s: f64,
    },
}

/// What a damaged input becomes: dropped, or passed on with this host stamp.
enum Fate {
    Dropped,
    Stamped(u64),
}

impl Damage {
    /// When the damage starts, ns on the undamaged host timeline.
    fn start_ns(&self, f: &Fixture) -> Option<u64> {
        match *self {
            Damage::None => None,
            Damage::DropFrames { from_s, .. }
            | Damage::DropDatagrams { from_s, .. }
            | Damage::ShiftHostStamps { from_s, .. }
            | Damage::DelayDatagrams { from_s, .. } => Some(f.at(from_s)),
        }
    }

    fn apply(&self, f: &Fixture, t_ns: u64, is_frame: bool) -> Fate {
        let within = |from_s: f64, to_s: f64| t_ns >= f.at(from_s) && t_ns < f.at(to_s);
        match *self {
            Damage::DropFrames { from_s, to_s } if is_frame && within(from_s, to_s) => {
                Fate::Dropped
            }
            Damage::DropDatagrams { from_s, to_s } if !is_frame && within(from_s, to_s) => {
                Fate::Dropped
            }
            Damage::ShiftHostStamps { from_s, by_s } if t_ns >= f.at(from_s) => {
                Fate::Stamped((t_ns as i64 + (by_s * NS_PER_S) as i64) as u64)
            }
            Damage::DelayDatagrams { from_s, by_s }
                if !is_frame && within(from_s, from_s + by_s) =>
            {
                Fate::Stamped(f.at(from_s + by_s))
            }
            _ => Fate::Stamped(t_ns),
        }
    }
}

/// A fused, damaged run and its database.
struct Fused {
    /// Holds the database; removed when the case ends.
    _dir: tempfile::TempDir,
    db_path: PathBuf,
    run: FusionRun,
    /// The database's online geo-tags, keyframes and gaps as they were just before the
    /// first damaged input.
    before: Snapshot,
    /// Host stamps (as fed) of the frames handed to the run, by frame id.
    frame_stamps_ns: Vec<u64>,
}

#[derive(Debug, Default)]
struct Snapshot {
    tagged: Vec<TaggedFrame>,
    keyframes: Vec<KeyframeRow>,
    gaps: Vec<GapRow>,
}

fn snapshot(path: &Path) -> Snapshot {
    let db = Database::open(path).expect("opening the database while it is written");
    Snapshot {
        tagged: db.tagged_frames(Source::Online).expect("online geo-tags"),
        keyframes: db.keyframes().expect("keyframes"),
        gaps: db.gaps().expect("gaps"),
    }
}

/// Feeds the fixture's run into a fusion run set up from `config`, merged by host time as
/// `feed_run_dir` does, with `damage` applied; flushes the database every [`FLUSH_EVERY`]
/// inputs and just before the damage starts; finishes the run and writes the final estimate.
fn fuse(config: &Config, damage: Damage) -> Fused {
    let f = fixture();
    let dir = tempfile::tempdir().expect("a directory for the database");
    let setup = setup_from_config(config, &f.run_dir, None).expect("setting the run up");
    let survey = setup.survey.clone();
    let mut run = FusionRun::new(setup.fuse).expect("a fusion run");
    let mut db = RunDatabase::create(dir.path(), config, &survey).expect("creating the database");

    let pcap = PcapFile::open(f.run_dir.join("lidar.pcap")).expect("lidar.pcap");
    let mut datagrams = pcap
        .datagrams(Some(DATA_PORT))
        .expect("reading lidar.pcap")
        .peekable();
    let store = FrameStore::open(&f.run_dir.join("camera")).expect("the frame store");
    let damage_ns = damage.start_ns(f);
    let mut before = None;
    let mut frame_stamps_ns = Vec::new();
    let mut next_frame = 0usize;
    let mut inputs = 0usize;
    loop {
        let frame = store.meta(next_frame);
        let datagram_t = datagrams.peek().map(|g| g.t_ns);
        let take_frame = match (frame.map(|m| m.t_host_ns), datagram_t) {
            (None, None) => break,
            (Some(_), None) => true,
            (None, Some(_)) => false,
            (Some(fr), Some(d)) => fr < d,
        };
        let t_ns = if take_frame {
            frame.map_or(0, |m| m.t_host_ns)
        } else {
            datagram_t.unwrap_or(0)
        };
        if before.is_none() && damage_ns.is_some_and(|d| t_ns >= d) {
            db.flush(&mut run).expect("flushing before the damage");
            before = Some(snapshot(db.path()));
        }
        let fate = damage.apply(f, t_ns, take_frame);
        if take_frame {
            let i = next_frame;
            next_frame += 1;
            let (Some(meta), Fate::Stamped(t)) = (frame, fate) else {
                continue;
            };
            let bytes = store
                .frame_checked(i)
                .expect("the simulated frame store is intact")
                .expect("the record exists");
            let mut meta = meta.to_camera(bytes.len());
            meta.t_host_ns = t;
            frame_stamps_ns.push(t);
            run.frame(&meta, bytes).expect("a camera frame");
        } else if let Some(g) = datagrams.next() {
            if let Fate::Stamped(t) = fate {
                run.datagram(t, g.payload).expect("a LIDAR datagram");
            }
        }
        inputs += 1;
        if inputs.is_multiple_of(FLUSH_EVERY) {
            db.flush(&mut run).expect("a periodic flush");
        }
    }
    run.finish().expect("the end-of-run pass");
    db.write_final(&mut run)
        .expect("writing the final estimate");
    let db_path = db.path().to_owned();
    drop(db);
    Fused {
        _dir: dir,
        db_path,
        run,
        before: before.unwrap_or_default(),
        frame_stamps_ns,
    }
}

impl Fused {
    fn database(&self) -> Database {
        Database::open(&self.db_path).expect("the finished database opens")
    }

    /// Every row written before the damage is still there, unchanged, and there were some.
    fn assert_nothing_before_lost(&self) {
        let db = self.database();
        let before = &self.before;
        assert!(
            !before.tagged.is_empty(),
            "no online geo-tags were written before the damage: the case tests nothing"
        );
        let ids: BTreeSet<u64> = before.tagged.iter().map(|t| t.frame.frame_id).collect();
        let after: Vec<TaggedFrame> = db
            .tagged_frames(Source::Online)
            .expect("online geo-tags")
            .into_iter()
            .filter(|t| ids.contains(&t.frame.frame_id))
            .collect();
        assert_eq!(
            after, before.tagged,
            "online geo-tags written before the damage"
        );
        let keyframes = db.keyframes().expect("keyframes");
        for k in &before.keyframes {
            assert!(
                keyframes.contains(k),
                "keyframe of marker {} pass {} lost",
                k.marker_id,
                k.pass
            );
        }
        let gaps = db.gaps().expect("gaps");
        for g in &before.gaps {
            assert!(gaps.contains(g), "gap lost: {g:?}");
        }
    }

    /// Every frame handed to the run has its six sensor rows and an online and a final
    /// geo-tag for each.
    fn assert_every_frame_tagged(&self) {
        let db = self.database();
        let n = self.frame_stamps_ns.len();
        assert!(n > 0, "no frames were fed");
        assert_eq!(
            db.frames().expect("frames").len(),
            n * SENSORS,
            "frame rows"
        );
        for source in [Source::Online, Source::Final] {
            let tagged = db.tagged_frames(source).expect("geo-tags");
            assert_eq!(tagged.len(), n * SENSORS, "{source} geo-tags");
            assert!(
                tagged
                    .iter()
                    .all(|t| t.pose.platform.x.is_finite() && t.pose.platform.y.is_finite()),
                "a {source} geo-tag is not finite"
            );
        }
        assert!(
            self.run
                .frames()
                .iter()
                .all(|f| f.online.is_some() && f.final_tag.is_some()),
            "a frame the run received has no tag"
        );
    }

    fn gaps(&self) -> Vec<GapRow> {
        self.database().gaps().expect("gaps")
    }

    /// The markers the run made keyframes of.
    fn keyframe_markers(&self) -> BTreeSet<u32> {
        self.run.keyframes().iter().map(|k| k.marker).collect()
    }
}

/// The undamaged run's online and final platform tag of each frame, by camera sequence id.
type CleanTags = Vec<(Option<u32>, Option<Tag>, Option<Tag>)>;

fn clean_tags() -> &'static CleanTags {
    static CLEAN: OnceLock<CleanTags> = OnceLock::new();
    CLEAN.get_or_init(|| {
        let clean = fuse(&fixture().config, Damage::None);
        clean
            .run
            .frames()
            .iter()
            .map(|f| (f.sequence, f.online, f.final_tag))
            .collect()
    })
}

impl Fused {
    /// The largest distance, metres, between a frame's platform position (online and final)
    /// and the same frame's in the undamaged run, and the number of frames compared.
    fn worst_against_clean(&self) -> (f64, usize) {
        let clean = clean_tags();
        let apart = |a: &Option<Tag>, b: &Option<Tag>| match (a, b) {
            (Some(a), Some(b)) => (a.platform.x - b.platform.x).hypot(a.platform.y - b.platform.y),
            _ => f64::INFINITY,
        };
        let mut worst = 0.0f64;
        for f in self.run.frames() {
            let (_, online, final_tag) = clean
                .iter()
                .find(|c| c.0 == f.sequence)
                .expect("the frame is in the undamaged run");
            worst = worst
                .max(apart(&f.online, online))
                .max(apart(&f.final_tag, final_tag));
        }
        (worst, self.run.frames().len())
    }
}

fn ns_to_s(f: &Fixture, t_ns: u64) -> f64 {
    (t_ns as f64 - f.t0_host_ns as f64) / NS_PER_S
}

#[test]
fn without_a_landmark_survey_every_marker_is_an_unprimed_landmark() {
    let mut config = fixture().config.clone();
    config.markers.landmarks = None;
    let fused = fuse(&config, Damage::None);
    fused.assert_every_frame_tagged();
    let db = fused.database();
    let landmarks = db.landmarks().expect("landmarks");
    let seen = fused.keyframe_markers();
    assert!(!seen.is_empty(), "no marker keyframes in the run");
    assert_eq!(
        landmarks.iter().map(|l| l.id).collect::<BTreeSet<_>>(),
        seen,
        "one landmark row per marker seen"
    );
    assert!(
        landmarks
            .iter()
            .all(|l| l.surveyed.is_none() && !l.in_survey),
        "a landmark claims a survey: {landmarks:?}"
    );
    let estimates = db
        .landmark_estimates(Source::Final)
        .expect("final landmark estimates");
    assert_eq!(
        estimates.iter().map(|e| e.id).collect::<BTreeSet<_>>(),
        seen,
        "every marker seen is estimated"
    );
    assert!(fused
        .run
        .keyframes()
        .iter()
        .all(|k| matches!(k.outcome, Some(KeyframeOutcome::Added { .. }))));
    assert_eq!(fused.gaps(), Vec::new(), "a clean run has no gaps");
}

/// Writes the fixture's survey without the markers `drop` into `dir`, returning its path.
fn survey_without(dir: &Path, drop: impl Fn(u32) -> bool) -> PathBuf {
    let f = fixture();
    let full = fusion::fuse::survey::read_survey(&RunDir::new(&f.run_dir).truth().survey_csv())
        .expect("the simulated survey");
    let mut text = String::from("id,x,y,z\n");
    for m in full.iter().filter(|m| !drop(m.id)) {
        text += &format!("{},{},{},{}\n", m.id, m.x_m, m.y_m, m.z_m.unwrap_or(0.9));
    }
    let path = dir.join("survey.csv");
    std::fs::write(&path, text).expect("writing the partial survey");
    path
}

/// Markers left out of the partial survey: every other one, so the run sees both kinds.
fn unsurveyed(id: u32) -> bool {
    id.is_multiple_of(2)
}

#[test]
fn marker_ids_missing_from_the_survey_are_added_unprimed_or_ignored() {
    let dir = tempfile::tempdir().expect("a directory for the survey");
    let mut config = fixture().config.clone();
    config.markers.landmarks = Some(survey_without(dir.path(), unsurveyed));

    config.markers.unknown_ids = UnknownIds::AddUnprimed;
    let added = fuse(&config, Damage::None);
    added.assert_every_frame_tagged();
    let seen = added.keyframe_markers();
    let unknown: BTreeSet<u32> = seen.iter().copied().filter(|&id| unsurveyed(id)).collect();
    assert!(
        !unknown.is_empty() && unknown.len() < seen.len(),
        "the run must see surveyed and unsurveyed markers, saw {seen:?}"
    );
    let db = added.database();
    let landmarks = db.landmarks().expect("landmarks");
    for id in &unknown {
        let row = landmarks.iter().find(|l| l.id == *id);
        assert!(
            row.is_some_and(|l| l.surveyed.is_none() && !l.in_survey),
            "unsurveyed marker {id}: {row:?}"
        );
    }
    let estimated: BTreeSet<u32> = db
        .landmark_estimates(Source::Final)
        .expect("final landmark estimates")
        .iter()
        .map(|e| e.id)
        .collect();
    assert!(
        unknown.is_subset(&estimated),
        "unsurveyed markers estimated"
    );
    assert!(added
        .run
        .keyframes()
        .iter()
        .all(|k| matches!(k.outcome, Some(KeyframeOutcome::Added { .. }))));
    assert_eq!(added.run.graph().unknown_ignored, 0);
    let added_keyframes = db.keyframes().expect("keyframes").len();
    assert_eq!(
        added_keyframes,
        added.run.keyframes().len(),
        "keyframe rows"
    );

    config.markers.unknown_ids = UnknownIds::Ignore;
    let ignored = fuse(&config, Damage::None);
    ignored.assert_every_frame_tagged();
    let of_unknown = ignored
        .run
        .keyframes()
        .iter()
        .filter(|k| unsurveyed(k.marker))
        .collect::<Vec<_>>();
    assert!(!of_unknown.is_empty(), "no keyframes of unsurveyed markers");
    assert!(of_unknown
        .iter()
        .all(|k| k.outcome == Some(KeyframeOutcome::UnknownIgnored)));
    assert_eq!(
        ignored.run.graph().unknown_ignored,
        of_unknown.len() as u64,
        "ignored keyframes counted"
    );
    let in_graph: BTreeSet<u32> = ignored.run.graph().landmark_ids().collect();
    assert!(
        in_graph.iter().all(|&id| !unsurveyed(id)),
        "an ignored marker is in the graph: {in_graph:?}"
    );
    let estimated: Vec<u32> = ignored
        .database()
        .landmark_estimates(Source::Final)
        .expect("final landmark estimates")
        .iter()
        .map(|e| e.id)
        .collect();
    assert!(
        estimated.iter().all(|&id| !unsurveyed(id)),
        "an ignored marker has an estimate: {estimated:?}"
    );
    assert!(
        ignored
            .run
            .keyframes()
            .iter()
            .filter(|k| !unsurveyed(k.marker))
            .all(|k| matches!(k.outcome, Some(KeyframeOutcome::Added { .. }))),
        "surveyed markers' keyframes are kept"
    );
}

#[test]
fn a_camera_gap_of_three_seconds_is_one_camera_gap_row() {
    let f = fixture();
    let (from_s, to_s) = (10.0, 13.0);
    let fused = fuse(&f.config, Damage::DropFrames { from_s, to_s });
    fused.assert_nothing_before_lost();
    fused.assert_every_frame_tagged();
    let gaps = fused.gaps();
    assert_eq!(gaps.len(), 1, "{gaps:?}");
    let g = &gaps[0];
    assert_eq!(g.kind, GapKind::Camera, "{g:?}");
    // From the last frame before the gap to the first after it: at most a frame period (0.1 s)
    // outside the dropped stretch.
    let (start, end) = (ns_to_s(f, g.t_start_ns), ns_to_s(f, g.t_end_ns));
    assert!(
        start <= from_s && start > from_s - 0.11,
        "gap starts at {start} s"
    );
    assert!(end >= to_s && end < to_s + 0.11, "gap ends at {end} s");
    assert!(
        fused.frame_stamps_ns.iter().any(|&t| t >= f.at(to_s + 5.0)),
        "frames well after the gap were fed"
    );
}

#[test]
fn a_lidar_gap_of_one_second_is_one_lidar_gap_row_and_frames_in_it_are_tagged() {
    let f = fixture();
    let (from_s, to_s) = (10.0, 11.0);
    let fused = fuse(&f.config, Damage::DropDatagrams { from_s, to_s });
    fused.assert_nothing_before_lost();
    fused.assert_every_frame_tagged();
    let gaps = fused.gaps();
    assert_eq!(gaps.len(), 1, "{gaps:?}");
    let g = &gaps[0];
    assert_eq!(g.kind, GapKind::Lidar, "{g:?}");
    // A packet is 0.29 ms.
    let (start, end) = (ns_to_s(f, g.t_start_ns), ns_to_s(f, g.t_end_ns));
    assert!(
        start <= from_s && start > from_s - 0.001,
        "gap starts at {start} s"
    );
    assert!(end >= to_s && end < to_s + 0.001, "gap ends at {end} s");
    let in_gap = fused
        .run
        .frames()
        .iter()
        .filter(|fr| fr.t_host_ns >= f.at(from_s) && fr.t_host_ns < f.at(to_s))
        .count();
    assert!(in_gap >= 9, "{in_gap} frames in the LIDAR gap");
    // Interpolated across the missing second (at walking speed, about a metre): within a
    // few centimetres of where the undamaged run put them (3.7 cm measured).
    let (worst, n) = fused.worst_against_clean();
    assert!(
        worst < 0.1,
        "a frame is {worst:.3} m off the undamaged run's tag ({n} frames)"
    );
}

/// The checks of a host clock step at `from_s` by `by_s`.
fn clock_step(by_s: f64) {
    let f = fixture();
    let from_s = 12.0;
    let fused = fuse(&f.config, Damage::ShiftHostStamps { from_s, by_s });
    fused.assert_nothing_before_lost();
    fused.assert_every_frame_tagged();
    let gaps = fused.gaps();
    assert_eq!(gaps.len(), 1, "{gaps:?}");
    let g = &gaps[0];
    assert_eq!(g.kind, GapKind::ClockJump, "{g:?}");
    // The row spans the step: from the last stamp before it to the first after it, in
    // whichever order the host clock put them.
    let (lo, hi) = (from_s.min(from_s + by_s), from_s.max(from_s + by_s));
    let (start, end) = (ns_to_s(f, g.t_start_ns), ns_to_s(f, g.t_end_ns));
    assert!(
        (start - lo).abs() < 0.001 && (end - hi).abs() < 0.001,
        "gap {start} s to {end} s for a step of {by_s} s at {from_s} s"
    );
    // The step is taken out of the later stamps, so every frame after it is tagged where
    // the undamaged run tagged it (a step left in bends the clock fit: metres off).
    let (worst, n) = fused.worst_against_clean();
    assert!(
        worst < 0.005,
        "a frame is {worst:.3} m off the undamaged run's tag ({n} frames)"
    );
}

#[test]
fn a_host_clock_jumping_forward_is_a_clock_jump_row_and_tags_stay() {
    clock_step(5.0);
}

#[test]
fn a_host_clock_jumping_backwards_is_a_clock_jump_row_and_tags_stay() {
    clock_step(-5.0);
}

#[test]
fn lidar_datagrams_delivered_late_are_no_clock_step() {
    let f = fixture();
    let fused = fuse(
        &f.config,
        Damage::DelayDatagrams {
            from_s: 12.0,
            by_s: 0.3,
        },
    );
    fused.assert_nothing_before_lost();
    fused.assert_every_frame_tagged();
    assert_eq!(
        fused.gaps(),
        Vec::new(),
        "late data is neither a gap nor a step"
    );
    // Taken for a step, the delay would move every later frame about 0.3 m.
    let (worst, n) = fused.worst_against_clean();
    assert!(
        worst < 0.01,
        "a frame is {worst:.3} m off the undamaged run's tag ({n} frames)"
    );
}
