//! The simulated Velodyne HDL-64E S2: every firing of every laser ray-cast from the moving cart.
//!
//! One upper+lower firing every 48 us, six per packet; at each firing the cart's true pose at
//! that instant places the sensor, so a scan is skewed by the motion exactly as a real one.
//! Encoder azimuths come from a head turning at `rpm` from `azimuth0_deg`; each laser's beam
//! direction is the one hal's decoder will reconstruct (the encoder azimuth interpolated to the
//! laser's firing time the decoder's way, in its single precision, and rounded to 0.01 deg as
//! it rounds, minus the laser's rotational correction), so the simulated geometry and the
//! decoded geometry share one set of angles.
//!
//! **Inverting the calibration.** The decoder (vendor model, [`hal::velodyne::decode`]) maps
//! a raw distance `m` to `P(m) = ((m + cx) cos(vert) sin(theta) - h cos(theta),
//! (m + cy) cos(vert) cos(theta) + h sin(theta), (m + cz) sin(vert) + v)` in the sensor frame.
//! Without two-point correction `cx = cy = cz = dist`, so `P` moves along the ray from the
//! offset origin `(-h cos, h sin, v)` and the raw distance is simply `range - dist`. Below
//! 25.04 m with two-point correction, `cx` and `cy` grow linearly with `|x|` and `|y|`, so `P`
//! leaves the ray slightly; the simulator then solves `n . (P(m) - q) = 0` for `m` by a Newton
//! step on the decoder's own forward model (`kx`, `ky` and hence `P` are linear in `m`, so one
//! step is exact), with `q` the noisy hit and `n` the surface normal: the decoded point lies on
//! the surface the beam hit. Raw distances are quantised to the 2 mm resolution.
//!
//! Range noise is Gaussian (seeded); there is no return into open space or beyond
//! `max_range_m`. Timestamps come from a sensor clock with an offset (microseconds past the
//! hour: it wraps), status bytes from [`StatusCycleEncoder`] carrying the calibration block,
//! and every packet is written by [`Repr::emit`].

use std::convert::Infallible;

use serde::{Deserialize, Serialize};

use super::raycast::RayCaster;
use super::rng::{mix64, NormalTable, Rng};
use super::run::HostTimeline;
use super::trajectory::Trajectory;
use super::world::World;
use hal::source::{LidarPacketMeta, LidarSource};
use hal::velodyne::calibration::Calibration;
use hal::velodyne::model::Model;
use hal::velodyne::packet::{
    Bank, Packet, Repr, AZIMUTH_UNITS_PER_REV, BLOCKS_PER_PACKET, MICROS_PER_HOUR, PAYLOAD_LEN,
    RETURNS_PER_BLOCK,
};
use hal::velodyne::status::{
    CalibrationBlock, CalibrationBlockMeta, StatusCycleEncoder, StatusError, UnitStatus,
};

const MODEL: Model = Model::Hdl64eS2;
const FIRINGS_PER_PACKET: usize = 6;
const FIRING_PERIOD_S: f64 = 48e-6;
const PACKET_PERIOD_S: f64 = FIRING_PERIOD_S * FIRINGS_PER_PACKET as f64;
/// Time from a packet's first firing to its last laser's firing, seconds (5 * 48 + 45.66 us).
const PACKET_SPAN_S: f64 = 285.66e-6;
/// Two-point calibration geometry of the HDL-64E manual, metres (as the decoder has it).
const FAR_POINT_M: f64 = 25.04;
const NEAR_POINT_X_M: f64 = 2.40;
const NEAR_POINT_Y_M: f64 = 1.93;
const AZIMUTH_UNITS: usize = AZIMUTH_UNITS_PER_REV as usize;

/// How the simulated LIDAR behaves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarSimConfig {
    /// Motor speed, revolutions per minute.
    pub rpm: f64,
    /// Standard deviation of the range noise, metres.
    pub range_noise_sigma_m: f64,
    /// No return beyond this range, metres.
    pub max_range_m: f64,
    /// Height of the LIDAR centre (the platform origin) above the floor, metres; the default
    /// puts it at the markers' (and the camera's) height.
    pub sensor_height_m: f64,
    /// Sensor clock at run time 0, microseconds (past an hour; may exceed one hour, it wraps).
    /// The default wraps 100 s into the run.
    pub sensor_clock_offset_us: f64,
    /// Sensor clock rate error, parts per million (positive = the sensor clock runs fast).
    pub sensor_clock_drift_ppm: f64,
    /// Head azimuth at run time 0, degrees (the sensor's own: clockwise from its +y).
    pub azimuth0_deg: f64,
    /// Delay from a packet's last firing to its host receive timestamp, microseconds.
    pub host_latency_us: f64,
    /// Seed of the range noise.
    pub seed: u64,
    /// The LIDAR's true mount on the platform, moved from the configured one (the platform
    /// origin, axes aligned) by this correction about its origin; set from the run's
    /// truth offsets (`[lidar]`), not a setting of its own.
    #[serde(skip)]
    pub mount: hal::ladybug::RigidCorrection,
}

impl Default for LidarSimConfig {
    fn default() -> Self {
        LidarSimConfig {
            rpm: 600.0,
            range_noise_sigma_m: 0.015,
            max_range_m: 120.0,
            sensor_height_m: super::world::MARKER_CENTRE_HEIGHT_M,
            sensor_clock_offset_us: 3_500_000_000.0,
            sensor_clock_drift_ppm: 0.0,
            azimuth0_deg: 0.0,
            host_latency_us: 150.0,
            seed: 1,
            mount: hal::ladybug::RigidCorrection::default(),
        }
    }
}

impl LidarSimConfig {
    /// The sensor clock reading at run time `t_s`, microseconds, not wrapped.
    pub fn sensor_clock_us(&self, t_s: f64) -> f64 {
        self.sensor_clock_offset_us + t_s * 1e6 * (1.0 + self.sensor_clock_drift_ppm * 1e-6)
    }

    /// Run time of a sensor clock reading (the inverse of [`Self::sensor_clock_us`]), seconds.
    pub fn run_time_s(&self, sensor_clock_us: f64) -> f64 {
        (sensor_clock_us - self.sensor_clock_offset_us)
            / (1e6 * (1.0 + self.sensor_clock_drift_ppm * 1e-6))
    }
}

/// One laser's constants for the beam direction and the inverse of the range model.
#[derive(Debug, Clone, Copy, Default)]
struct Beam {
    enabled: bool,
    cos_rot: f64,
    sin_rot: f64,
    cos_vert: f64,
    sin_vert: f64,
    dist: f64,
    dist_x: f64,
    dist_y: f64,
    vert_offset: f64,
    horiz_offset: f64,
    two_pt: bool,
}

/// The simulated HDL-64E S2: a [`LidarSource`] over a world and a trajectory.
#[derive(Debug, Clone)]
pub struct LidarSimulator {
    caster: RayCaster,
    trajectory: Trajectory,
    config: LidarSimConfig,
    timeline: HostTimeline,
    beams: [Beam; 64],
    /// (cos, sin) of every whole centidegree.
    azimuth_table: Box<[[f64; 2]]>,
    /// The decoder's firing-time offsets from each block's firing start, single precision.
    dt_s: [[f32; RETURNS_PER_BLOCK]; BLOCKS_PER_PACKET],
    rate_baseline_s: f32,
    distance_resolution_m: f64,
    status: StatusCycleEncoder,
    /// Raw intensity by texture id (dense; ids beyond the table read as mid grey).
    intensity_by_texture: Vec<u8>,
    sensor_z_m: f64,
    first_packet: u64,
    next_packet: u64,
    end_packet: u64,
    rng: Rng,
    normal: NormalTable,
    repr: Repr,
    /// The mount's rotation (platform from the LIDAR's configured axes) and origin in P.
    mount_r: [[f64; 3]; 3],
    mount_t: [f64; 3],
}

impl LidarSimulator {
    /// A simulator of the whole `trajectory` (or of `[start_s, start_s + duration_s)` of it)
    /// in `world`, encoding distances for (and streaming) `calibration`, a 64-laser one.
    pub fn new(
        world: &World,
        trajectory: Trajectory,
        calibration: &Calibration,
        config: LidarSimConfig,
        timeline: HostTimeline,
        start_s: f64,
        duration_s: Option<f64>,
    ) -> Result<LidarSimulator, StatusError> {
        let status = StatusCycleEncoder::new(CalibrationBlock::from_calibration(
            calibration,
            &CalibrationBlockMeta {
                motor_rpm: config.rpm.round() as i16,
                ..CalibrationBlockMeta::default()
            },
        )?);
        let mut beams = [Beam::default(); 64];
        for l in &calibration.lasers {
            if let Some(b) = beams.get_mut(usize::from(l.laser_id)) {
                // The decoder works in single precision: take its angles.
                let rot = l.rot_correction_rad as f32 as f64;
                let vert = l.vert_correction_rad as f32 as f64;
                *b = Beam {
                    enabled: true,
                    cos_rot: (rot as f32).cos() as f64,
                    sin_rot: (rot as f32).sin() as f64,
                    cos_vert: (vert as f32).cos() as f64,
                    sin_vert: (vert as f32).sin() as f64,
                    dist: l.dist_correction_m as f32 as f64,
                    dist_x: l.dist_correction_x_m as f32 as f64,
                    dist_y: l.dist_correction_y_m as f32 as f64,
                    vert_offset: l.vert_offset_m as f32 as f64,
                    horiz_offset: l.horiz_offset_m as f32 as f64,
                    two_pt: l.two_pt_correction_available,
                };
            }
        }
        let deg_to_rad = (std::f64::consts::PI / 180.0) as f32;
        let azimuth_table: Box<[[f64; 2]]> = (0..AZIMUTH_UNITS)
            .map(|i| {
                // The decoder's table: 0.01f * i * (float)(pi / 180), cosf/sinf.
                let a = 0.01f32 * i as f32 * deg_to_rad;
                [a.cos() as f64, a.sin() as f64]
            })
            .collect();
        let timing = MODEL.timing_table_s();
        let mut dt_s = [[0f32; RETURNS_PER_BLOCK]; BLOCKS_PER_PACKET];
        for (k, row) in dt_s.iter_mut().enumerate() {
            let t0 = timing[MODEL.firing_start_block(k)][0];
            for (j, dt) in row.iter_mut().enumerate() {
                *dt = timing[k][j] - t0;
            }
        }
        let max_id = world.textures.iter().map(|t| t.id).max().unwrap_or(0);
        let mut intensity_by_texture = vec![100u8; (max_id as usize + 1).min(1 << 16)];
        for t in &world.textures {
            if let Some(v) = intensity_by_texture.get_mut(t.id as usize) {
                *v = (10.0 + 200.0 * t.reflectivity).round().clamp(0.0, 255.0) as u8;
            }
        }
        let first_packet = (start_s.max(0.0) / PACKET_PERIOD_S).ceil() as u64;
        let end_s = duration_s.map_or(trajectory.duration_s(), |d| {
            (start_s + d).min(trajectory.duration_s())
        });
        let end_packet = (end_s / PACKET_PERIOD_S).floor() as u64;
        let (mount_r, mount_t) = (config.mount.rotation(), config.mount.translation());
        Ok(LidarSimulator {
            caster: RayCaster::new(world),
            trajectory,
            sensor_z_m: world.floor_z_m + config.sensor_height_m,
            rng: Rng::new(mix64(config.seed ^ 0x11DA_5EED)),
            config,
            timeline,
            beams,
            azimuth_table,
            dt_s,
            rate_baseline_s: timing[BLOCKS_PER_PACKET - 1][0] - timing[0][0],
            distance_resolution_m: calibration.distance_resolution_m,
            status,
            intensity_by_texture,
            first_packet,
            next_packet: first_packet,
            end_packet: end_packet.max(first_packet),
            normal: NormalTable::new(),
            repr: Repr::default(),
            mount_r,
            mount_t,
        })
    }

    /// The settings in force.
    pub fn config(&self) -> &LidarSimConfig {
        &self.config
    }

    /// The trajectory the sensor rides on.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The world's ray-casting index.
    pub fn caster(&self) -> &RayCaster {
        &self.caster
    }

    /// Packets the stream holds in all.
    pub fn packet_count(&self) -> u64 {
        self.end_packet - self.first_packet
    }

    /// Run time of packet number `index`'s first firing, seconds.
    pub fn packet_time_s(index: u64) -> f64 {
        index as f64 * PACKET_PERIOD_S
    }

    /// The next packet's meaning and its host receive time (ns on the host timeline), or
    /// `None` at the end of the stream.
    pub fn next_repr(&mut self) -> Option<(&Repr, u64)> {
        if self.next_packet >= self.end_packet {
            return None;
        }
        let index = self.next_packet;
        self.next_packet += 1;
        self.fill(index);
        let t_host_s =
            Self::packet_time_s(index) + PACKET_SPAN_S + self.config.host_latency_us * 1e-6;
        Some((&self.repr, self.timeline.host_ns(t_host_s)))
    }

    /// Writes the next packet into `buf` through [`Repr::emit`]; returns its host receive time,
    /// or `None` at the end of the stream.
    pub fn next_packet_bytes(&mut self, buf: &mut [u8; PAYLOAD_LEN]) -> Option<u64> {
        let (repr, t_host_ns) = self.next_repr()?;
        repr.emit(&mut Packet::new_unchecked(&mut buf[..]));
        Some(t_host_ns)
    }

    /// Computes packet `index` into `self.repr`.
    fn fill(&mut self, index: u64) {
        let t0_s = Self::packet_time_s(index);
        let sensor_us = self.config.sensor_clock_us(t0_s);
        self.repr.timestamp_us =
            (sensor_us.round().max(0.0) as u64 % u64::from(MICROS_PER_HOUR)) as u32;
        (self.repr.status_type, self.repr.status_value) = self
            .status
            .status_bytes(index, &UnitStatus::simulated(sensor_us));

        // Encoder azimuths: whole ticks of a head turning at a constant rate.
        let centideg_per_s = self.config.rpm / 60.0 * f64::from(AZIMUTH_UNITS_PER_REV);
        let mut encoder = [0u16; FIRINGS_PER_PACKET];
        for (f, e) in encoder.iter_mut().enumerate() {
            let t = t0_s + f as f64 * FIRING_PERIOD_S;
            let a = (self.config.azimuth0_deg * 100.0 + centideg_per_s * t)
                .rem_euclid(f64::from(AZIMUTH_UNITS_PER_REV));
            *e = (a as u16).min(AZIMUTH_UNITS_PER_REV - 1);
        }
        // The rotation rate exactly as the decoder derives it from blocks 0 and 11.
        let advance =
            (i32::from(encoder[FIRINGS_PER_PACKET - 1]) - i32::from(encoder[0]) + 36_000) % 36_000;
        let rate = advance as f32 / self.rate_baseline_s;

        let max_range = self.config.max_range_m;
        let sigma = self.config.range_noise_sigma_m;
        let inv_resolution = 1.0 / self.distance_resolution_m;
        for (f, &enc) in encoder.iter().enumerate() {
            let t = t0_s + f as f64 * FIRING_PERIOD_S;
            let pose = self.trajectory.pose_at(t);
            let (sy, cy) = pose.yaw_rad.sin_cos();
            let m = &self.mount_r;
            // L -> E: v_P = M (l.y, -l.x, l.z) (M: the mount's rotation, identity unless the
            // truth offsets turn the LIDAR), then the yaw.
            let to_e = |l: [f64; 3]| -> [f64; 3] {
                let n = [l[1], -l[0], l[2]];
                let [px, py, pz] =
                    [0, 1, 2].map(|i| m[i][0] * n[0] + m[i][1] * n[1] + m[i][2] * n[2]);
                [cy * px - sy * py, sy * px + cy * py, pz]
            };
            let to_l = |e: [f64; 3]| -> [f64; 3] {
                let p = [cy * e[0] + sy * e[1], -sy * e[0] + cy * e[1], e[2]];
                let [nx, ny, nz] =
                    [0, 1, 2].map(|j| m[0][j] * p[0] + m[1][j] * p[1] + m[2][j] * p[2]);
                [-ny, nx, nz]
            };
            let mt = self.mount_t;
            let origin = [
                pose.x_m + cy * mt[0] - sy * mt[1],
                pose.y_m + sy * mt[0] + cy * mt[1],
                self.sensor_z_m + mt[2],
            ];
            for bank in [Bank::Upper, Bank::Lower] {
                let k = 2 * f + usize::from(bank == Bank::Lower);
                let block = &mut self.repr.blocks[k];
                block.bank = bank;
                block.azimuth_centideg = enc;
                let dt = &self.dt_s[k];
                for (j, (ret, &dt_j)) in block.returns.iter_mut().zip(dt).enumerate() {
                    let laser = usize::from(MODEL.laser_id(bank, j));
                    let b = &self.beams[laser];
                    ret.distance_raw = 0;
                    ret.intensity = 0;
                    if !b.enabled {
                        continue;
                    }
                    // The decoder's interpolated, rounded azimuth (see decode.rs).
                    let a = (((f32::from(enc) + rate * dt_j) + 36_000.0) + 0.5) as i32 as u32;
                    let a = a.wrapping_sub(AZIMUTH_UNITS_PER_REV as u32);
                    let a = if a >= 36_000 { a - 36_000 } else { a };
                    let a = if a >= 36_000 { a - 36_000 } else { a };
                    let [ca, sa] = self.azimuth_table[(a as usize).min(AZIMUTH_UNITS - 1)];
                    let cos_t = ca * b.cos_rot + sa * b.sin_rot;
                    let sin_t = sa * b.cos_rot - ca * b.sin_rot;
                    let dir_l = [b.cos_vert * sin_t, b.cos_vert * cos_t, b.sin_vert];
                    let off_l = [
                        -b.horiz_offset * cos_t,
                        b.horiz_offset * sin_t,
                        b.vert_offset,
                    ];
                    let dir_e = to_e(dir_l);
                    let off_e = to_e(off_l);
                    let o = [
                        origin[0] + off_e[0],
                        origin[1] + off_e[1],
                        origin[2] + off_e[2],
                    ];
                    let Some(hit) = self.caster.cast(o, dir_e, max_range) else {
                        continue;
                    };
                    let bits = self.rng.next_u64();
                    let range = hit.t_m + sigma * self.normal.sample(bits);
                    let m = if b.two_pt && range - b.dist < FAR_POINT_M {
                        let n_l = to_l(hit.normal);
                        let q = [
                            off_l[0] + range * dir_l[0],
                            off_l[1] + range * dir_l[1],
                            off_l[2] + range * dir_l[2],
                        ];
                        solve_two_point(b, sin_t, cos_t, n_l, dir_l, q, range - b.dist)
                    } else {
                        range - b.dist
                    };
                    // Round half up by truncation (no libm call in the hot loop): a negative
                    // raw distance (a return closer than the laser's distance correction,
                    // 1.5 m on some lasers) cannot be sent and is no return, as on the unit.
                    let raw = m * inv_resolution + 0.5;
                    if (1.0..=f64::from(u16::MAX)).contains(&raw) {
                        ret.distance_raw = raw as u16;
                        let base = self
                            .intensity_by_texture
                            .get(hit.texture as usize)
                            .copied()
                            .unwrap_or(100);
                        // A little speckle, from bits the noise did not use.
                        ret.intensity = base.saturating_add(((bits >> 40) & 0x0f) as u8);
                    }
                }
            }
        }
    }
}

/// The decoder's two-point forward model at raw distance `m` (metres): the point and its
/// derivative by `m`, sensor frame.
#[inline]
fn two_point_model(b: &Beam, sin_t: f64, cos_t: f64, m: f64) -> ([f64; 3], [f64; 3]) {
    let u = m + b.dist;
    let sx = (b.cos_vert * sin_t).abs();
    let sy = (b.cos_vert * cos_t).abs();
    // Multiplications by the reciprocals: a division by a constant stays a division in
    // floating point, and four of them per ray were a measurable share of the simulation.
    const INV_SPAN_X: f64 = 1.0 / (FAR_POINT_M - NEAR_POINT_X_M);
    const INV_SPAN_Y: f64 = 1.0 / (FAR_POINT_M - NEAR_POINT_Y_M);
    let dkx = sx * INV_SPAN_X;
    let dky = sy * INV_SPAN_Y;
    let kx = (u * sx - NEAR_POINT_X_M) * INV_SPAN_X;
    let ky = (u * sy - NEAR_POINT_Y_M) * INV_SPAN_Y;
    let cx = kx * b.dist + (1.0 - kx) * b.dist_x;
    let cy = ky * b.dist + (1.0 - ky) * b.dist_y;
    let cz = (cx + cy) * 0.5;
    let dcx = dkx * (b.dist - b.dist_x);
    let dcy = dky * (b.dist - b.dist_y);
    let p = [
        (m + cx) * b.cos_vert * sin_t - b.horiz_offset * cos_t,
        (m + cy) * b.cos_vert * cos_t + b.horiz_offset * sin_t,
        (m + cz) * b.sin_vert + b.vert_offset,
    ];
    let dp = [
        (1.0 + dcx) * b.cos_vert * sin_t,
        (1.0 + dcy) * b.cos_vert * cos_t,
        (1.0 + (dcx + dcy) * 0.5) * b.sin_vert,
    ];
    (p, dp)
}

/// The raw distance (metres) whose two-point-corrected point lies on the plane through `q`
/// with normal `n` (or, at grazing incidence, on the plane through `q` across the beam):
/// `n . (P(m) - q) = 0` with the decoder's forward model `P`.
#[inline]
fn solve_two_point(
    b: &Beam,
    sin_t: f64,
    cos_t: f64,
    n: [f64; 3],
    dir: [f64; 3],
    q: [f64; 3],
    m0: f64,
) -> f64 {
    let dot = |a: [f64; 3], c: [f64; 3]| a[0] * c[0] + a[1] * c[1] + a[2] * c[2];
    let n = if dot(n, dir).abs() > 0.2 { n } else { dir };
    // m + cx and m + cy are linear in m (kx and ky are), so P is linear in m and one
    // Newton step from any start is the exact solution.
    let (p, dp) = two_point_model(b, sin_t, cos_t, m0);
    let g = dot(n, [p[0] - q[0], p[1] - q[1], p[2] - q[2]]);
    let dg = dot(n, dp);
    let m = if dg.abs() > 1e-9 { m0 - g / dg } else { m0 };
    // Past the far point the decoder does not apply the correction: the plain inverse holds.
    if m < FAR_POINT_M {
        m
    } else {
        m0
    }
}

/// The simulator is a LIDAR backend like a socket or a replay; host times are on the run's
/// [`HostTimeline`].
impl LidarSource for LidarSimulator {
    type Error = Infallible;

    fn next_packet(&mut self, buf: &mut [u8]) -> Result<Option<LidarPacketMeta>, Infallible> {
        let mut bytes = [0u8; PAYLOAD_LEN];
        let Some(t_host_ns) = self.next_packet_bytes(&mut bytes) else {
            return Ok(None);
        };
        let n = buf.len().min(PAYLOAD_LEN);
        buf[..n].copy_from_slice(&bytes[..n]);
        Ok(Some(LidarPacketMeta {
            len: PAYLOAD_LEN,
            t_host_ns,
            source: None,
            dst_port: 2368,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::super::trajectory::TrajectoryConfig;
    use super::*;
    use hal::velodyne::scan::{ScanAssembler, ScanConfig, SensorClockUnwrapper};
    use hal::velodyne::status::StatusCycleAssembler;

    fn simulator(config: LidarSimConfig, start_s: f64, seconds: f64) -> LidarSimulator {
        let world = World::thesis_hallway();
        let trajectory =
            Trajectory::new(&world.path, &TrajectoryConfig::default()).expect("trajectory");
        LidarSimulator::new(
            &world,
            trajectory,
            &Calibration::builtin_hdl64e_s2(),
            config,
            HostTimeline::default(),
            start_s,
            Some(seconds),
        )
        .expect("simulator")
    }

    /// Decodes the simulator's packets with hal's scan assembler and the same calibration,
    /// puts every `stride`-th point into E with the true pose at its firing time, and returns
    /// the points' distances to the world's surfaces.
    fn surface_distances(sim: &mut LidarSimulator, stride: usize) -> Vec<f64> {
        let cal = Calibration::builtin_hdl64e_s2();
        let config = sim.config().clone();
        let mut scans =
            ScanAssembler::new(Model::Hdl64eS2, &cal, ScanConfig::default()).expect("assembler");
        let mut clock = SensorClockUnwrapper::new();
        let mut first: Option<(i64, f64)> = None;
        let mut dists = Vec::new();
        let mut buf = [0u8; PAYLOAD_LEN];
        let index0 = sim.next_packet;
        let mut collected = Vec::new();
        while sim.next_packet_bytes(&mut buf).is_some() {
            let stamp = Packet::new_unchecked(&buf[..]).timestamp_us();
            let unwrapped = clock.unwrap_us(stamp);
            // Run time of the unwrapped clock's zero.
            first.get_or_insert((unwrapped, LidarSimulator::packet_time_s(index0)));
            if let Some(scan) = scans.push_bytes(&buf).expect("valid packet") {
                collected.push(scan);
            }
        }
        collected.extend(scans.finish());
        let (u0, t0) = first.expect("packets");
        let caster = sim.caster().clone();
        let z0 = config.sensor_height_m;
        for scan in &collected {
            for p in scan.points.iter().step_by(stride) {
                let t = t0 + (scan.point_time_us(p) - u0 as f64) / 1e6;
                let t = t / (1.0 + config.sensor_clock_drift_ppm * 1e-6);
                let pose = sim.trajectory().pose_at(t);
                let (s, c) = pose.yaw_rad.sin_cos();
                let (px, py, pz) = (p.y as f64, -(p.x as f64), p.z as f64);
                let e = [
                    pose.x_m + c * px - s * py,
                    pose.y_m + s * px + c * py,
                    z0 + pz,
                ];
                dists.push(caster.distance_to_surface_m(e));
            }
        }
        dists
    }

    fn median(mut v: Vec<f64>) -> f64 {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    #[test]
    fn decoded_points_lie_on_the_world_at_default_noise() {
        // 0.6 s while driving down the first corridor at cruise speed (the wrap is at 100 s).
        let mut sim = simulator(LidarSimConfig::default(), 40.0, 0.6);
        let d = surface_distances(&mut sim, 5);
        assert!(d.len() > 100_000, "{} points", d.len());
        let med = median(d);
        assert!(med <= 0.02, "median point-to-surface distance {med} m");
    }

    #[test]
    fn without_noise_the_calibration_inverse_is_exact_to_quantisation() {
        let mut sim = simulator(
            LidarSimConfig {
                range_noise_sigma_m: 0.0,
                ..LidarSimConfig::default()
            },
            99.8, // across the sensor clock's hourly wrap (at 100 s), at cruise speed
            0.4,
        );
        let mut d = surface_distances(&mut sim, 3);
        d.sort_by(f64::total_cmp);
        let med = d[d.len() / 2];
        let p99 = d[d.len() * 99 / 100];
        assert!(med < 0.002, "median {med}");
        assert!(p99 < 0.01, "99th percentile {p99}");
    }

    #[test]
    fn same_seed_same_bytes_other_seed_other_bytes() {
        let run = |seed| {
            let mut sim = simulator(
                LidarSimConfig {
                    seed,
                    ..LidarSimConfig::default()
                },
                30.0,
                0.05,
            );
            let mut out = Vec::new();
            let mut buf = [0u8; PAYLOAD_LEN];
            while let Some(t) = sim.next_packet_bytes(&mut buf) {
                out.extend_from_slice(&t.to_le_bytes());
                out.extend_from_slice(&buf);
            }
            out
        };
        let a = run(5);
        assert!(!a.is_empty());
        assert_eq!(a, run(5));
        assert_ne!(a, run(6));
    }

    #[test]
    fn status_cycle_yields_the_calibration_and_the_clock_wraps() {
        let cal = Calibration::builtin_hdl64e_s2();
        // Packet 343403 (98.9 s) is 2283 packets into a 4160-packet calibration block: the
        // next whole block starts 0.54 s later and ends before 100.7 s, past the clock wrap.
        let mut sim = simulator(LidarSimConfig::default(), 98.9, 1.8);
        let mut assembler = StatusCycleAssembler::new();
        let mut block = None;
        let mut buf = [0u8; PAYLOAD_LEN];
        let mut stamps = Vec::new();
        while sim.next_packet_bytes(&mut buf).is_some() {
            let p = Packet::new_checked(&buf[..]).expect("valid packet");
            stamps.push(p.timestamp_us());
            block = block.or(assembler.push(p.status_type(), p.status_value()));
        }
        let recovered = block
            .expect("a whole calibration block")
            .to_calibration()
            .expect("block decodes");
        assert_eq!(recovered.lasers.len(), 64);
        for (a, b) in recovered.lasers.iter().zip(&cal.lasers) {
            assert!((a.vert_correction_rad - b.vert_correction_rad).abs() < 1e-3);
            assert!((a.dist_correction_m - b.dist_correction_m).abs() < 1e-3);
        }
        assert!(stamps.windows(2).any(|w| w[1] < w[0]), "the clock wraps");
        assert!(stamps
            .windows(2)
            .all(|w| (w[1] + MICROS_PER_HOUR - w[0]) % MICROS_PER_HOUR == 288));
    }
}
