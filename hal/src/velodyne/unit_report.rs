//! What a Velodyne says about itself in a capture: the unit status (firmware, GPS state,
//! temperature, its clock) and the calibration block an HDL-64E S2 streams through the status
//! bytes of its data packets, read out of a pcap in one pass.
//!
//! The unit says this only through those two bytes per packet ([`super::status`]): nine
//! header packets and seven block bytes per 16-packet cycle, a whole block every 4,160
//! packets. Both readers of a capture (the recorder's provenance at stop, and `truthcart
//! lidar` choosing a calibration) run the same [`StatusCycleAssembler`] over the same
//! datagrams, so the rules of which packets count and which block is kept live here once.

use super::calibration::Calibration;
use super::packet::Packet;
use super::status::{CalibrationBlock, StatusCycleAssembler, UnitStatus};
use crate::pcap::{PcapFile, PcapReadError};

/// What [`UnitReport::from_capture`] read.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UnitReportCounts {
    /// Datagrams to the data port read, well-formed or not.
    pub datagrams: u64,
    /// Of them, data packets whose status bytes were fed to the assembler.
    pub packets: u64,
    /// Of them, datagrams that are not data packets. Malformed packets are in a recording
    /// too (nothing the sensor sent is dropped); they carry no trustworthy status bytes and
    /// are skipped.
    pub malformed: u64,
    /// Calibration blocks completed that passed [`CalibrationBlock::check`].
    pub blocks: u64,
    /// Of them, blocks whose lasers did not decode ([`CalibrationBlock::to_calibration`]).
    pub rejected_blocks: u64,
    /// Times the status-type sequence broke (lost or foreign packets) after synchronising.
    pub sequence_breaks: u64,
}

/// The unit status and calibration block a capture's status bytes carry.
#[derive(Debug, Clone, Default)]
pub struct UnitReport {
    /// The unit's status from its latest complete run of header packets: as of `block` when
    /// there is one, else at the end of the read. `None` when no cycle's nine headers were
    /// read in sequence (an HDL-32E, whose status bytes are constant factory values, or an
    /// S2 capture shorter than a cycle).
    pub unit: Option<UnitStatus>,
    /// The first calibration block completed: 260 consecutive intact cycles from `UNIT#`
    /// that pass [`CalibrationBlock::check`].
    pub block: Option<CalibrationBlock>,
    /// The per-laser calibration of the first block that decodes: `block`'s, unless its
    /// lasers do not decode; such a block is counted in
    /// [`rejected_blocks`](UnitReportCounts::rejected_blocks), logged, and the read goes on
    /// for the next pass.
    pub calibration: Option<Calibration>,
    /// What was read.
    pub counts: UnitReportCounts,
}

impl UnitReport {
    /// Reads the status bytes of the data packets sent to `data_port` in `file`, from the
    /// start, until a block decodes to a calibration, or `max_packets` data packets (not
    /// counting malformed datagrams) have been read, or the capture ends.
    ///
    /// Fails only if the capture's datagrams cannot be read at all; a capture without a
    /// status cycle gives a report with nothing in it but the counts.
    pub fn from_capture(
        file: &PcapFile,
        data_port: u16,
        max_packets: Option<usize>,
    ) -> Result<UnitReport, PcapReadError> {
        let mut datagrams = file.datagrams(Some(data_port))?;
        let mut assembler = StatusCycleAssembler::new();
        let mut report = UnitReport::default();
        let counts = &mut report.counts;
        while max_packets.is_none_or(|max| counts.packets < max as u64) {
            let Some(datagram) = datagrams.next() else {
                break;
            };
            counts.datagrams += 1;
            let Ok(packet) = Packet::new_checked(datagram.payload) else {
                counts.malformed += 1;
                continue;
            };
            counts.packets += 1;
            let Some(block) = assembler.push(packet.status_type(), packet.status_value()) else {
                continue;
            };
            if report.block.is_none() {
                report.unit = assembler.unit_status();
                report.block = Some(block.clone());
            }
            match block.to_calibration() {
                Ok(calibration) => {
                    report.calibration = Some(calibration);
                    break;
                }
                Err(e) => {
                    counts.rejected_blocks += 1;
                    log::warn!("streamed calibration block rejected: {e}");
                }
            }
        }
        if report.block.is_none() {
            report.unit = assembler.unit_status();
        }
        report.counts.blocks = assembler.blocks_found();
        report.counts.sequence_breaks = assembler.sequence_breaks();
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::pcap::{PcapWriter, PcapWriterOptions};
    use crate::test_files::{HDL32E_PCAP, SZTAKI_YAML};
    use crate::velodyne::status::{PACKETS_PER_BLOCK, PACKETS_PER_CYCLE};
    use crate::velodyne::test_pattern::{TestPattern, TestPatternConfig};
    use crate::velodyne::{DATA_PORT, POSITION_PORT};

    fn sztaki() -> Calibration {
        Calibration::from_ros_yaml(SZTAKI_YAML).expect("sztaki calibration parses")
    }

    /// Writes `packets` packets of an HDL-64E S2 test pattern streaming `calibration` to
    /// `path`, skipping the first `skip` and putting a short (malformed) datagram after every
    /// `malformed_every`-th.
    fn write_capture(
        path: &Path,
        calibration: &Calibration,
        packets: u64,
        skip: u64,
        malformed_every: Option<u64>,
    ) {
        let config = TestPatternConfig {
            packets: Some(skip + packets),
            ..TestPatternConfig::default()
        };
        let mut pattern = TestPattern::new(config, calibration).expect("pattern");
        let mut writer = PcapWriter::create(path, PcapWriterOptions::default()).expect("pcap");
        let mut t_ns = 1_700_000_000_000_000_000u64;
        let mut n = 0u64;
        while let Some(bytes) = pattern.next_bytes() {
            n += 1;
            if n <= skip {
                continue;
            }
            writer.write_payload(t_ns, &bytes).expect("write");
            t_ns += 288_000;
            if malformed_every.is_some_and(|every| n.is_multiple_of(every)) {
                writer.write_payload(t_ns, &bytes[..100]).expect("write");
            }
        }
        writer.sync().expect("sync");
    }

    #[test]
    fn a_synthetic_s2_capture_reports_its_unit_and_block() {
        let dir = tempfile::tempdir().expect("tempdir");
        let pcap = dir.path().join("s2.pcap");
        let calibration = sztaki();
        write_capture(&pcap, &calibration, 6_000, 0, None);
        let file = PcapFile::open(&pcap).expect("open");
        let report = UnitReport::from_capture(&file, DATA_PORT, None).expect("read");

        let unit = report.unit.expect("unit status");
        assert_eq!(unit.firmware_version, 0x38);
        assert_eq!(unit.temperature_c, 40);
        assert_eq!(unit.gps_status, 0);
        let block = report.block.as_ref().expect("block");
        assert_eq!(block.meta().motor_rpm, 600);
        let streamed = report.calibration.as_ref().expect("calibration");
        assert!(
            calibration.compare(streamed).is_empty(),
            "the streamed block decodes to the calibration it was made from"
        );
        // The pattern starts at a cycle's first header: the first block completes with the
        // 4,160th packet, and the read stops there.
        assert_eq!(
            report.counts,
            UnitReportCounts {
                datagrams: PACKETS_PER_BLOCK as u64,
                packets: PACKETS_PER_BLOCK as u64,
                malformed: 0,
                blocks: 1,
                rejected_blocks: 0,
                sequence_breaks: 0,
            }
        );

        // Nothing on another port.
        let other = UnitReport::from_capture(&file, POSITION_PORT, None).expect("read");
        assert!(other.unit.is_none() && other.block.is_none() && other.calibration.is_none());
        assert_eq!(other.counts, UnitReportCounts::default());
    }

    #[test]
    fn a_capture_may_start_mid_cycle_and_carry_malformed_datagrams() {
        let dir = tempfile::tempdir().expect("tempdir");
        let pcap = dir.path().join("s2.pcap");
        // Start 100 packets into the block (in the middle of a cycle): the read synchronises
        // on the next header and needs one whole block from the next `UNIT#` on.
        write_capture(
            &pcap,
            &sztaki(),
            2 * PACKETS_PER_BLOCK as u64,
            100,
            Some(1_000),
        );
        let file = PcapFile::open(&pcap).expect("open");
        let report = UnitReport::from_capture(&file, DATA_PORT, None).expect("read");
        assert!(report.block.is_some() && report.calibration.is_some());
        assert_eq!(report.unit.map(|u| u.firmware_version), Some(0x38));
        let counts = report.counts;
        // From packet 100 to the end of the second block.
        assert_eq!(counts.packets, 2 * PACKETS_PER_BLOCK as u64 - 100);
        // One after each 1,000th packet of the pattern, 1,000 to 8,000.
        assert_eq!(counts.malformed, 8, "{counts:?}");
        assert_eq!(counts.datagrams, counts.packets + counts.malformed);
        // A malformed datagram is skipped, not a break in the cycle.
        assert_eq!(counts.sequence_breaks, 0);
    }

    #[test]
    fn max_packets_bounds_the_read() {
        let dir = tempfile::tempdir().expect("tempdir");
        let pcap = dir.path().join("s2.pcap");
        write_capture(&pcap, &sztaki(), 6_000, 0, Some(10));
        let file = PcapFile::open(&pcap).expect("open");
        let report = UnitReport::from_capture(&file, DATA_PORT, Some(1_000)).expect("read");
        // A cycle's headers are read, no whole block.
        assert_eq!(report.unit.map(|u| u.temperature_c), Some(40));
        assert!(report.block.is_none() && report.calibration.is_none());
        assert_eq!(report.counts.packets, 1_000);
        assert_eq!(report.counts.malformed, 99);
        // Headers only: fewer packets than one cycle give no unit status.
        let report =
            UnitReport::from_capture(&file, DATA_PORT, Some(PACKETS_PER_CYCLE / 2)).expect("read");
        assert!(report.unit.is_none());
    }

    #[test]
    fn a_block_whose_lasers_do_not_decode_is_kept_but_gives_no_calibration() {
        let dir = tempfile::tempdir().expect("tempdir");
        let pcap = dir.path().join("s2.pcap");
        let mut bad = sztaki();
        bad.lasers[7].min_intensity = 200;
        bad.lasers[7].max_intensity = 10;
        write_capture(&pcap, &bad, 3 * PACKETS_PER_BLOCK as u64, 0, None);
        let file = PcapFile::open(&pcap).expect("open");
        let report = UnitReport::from_capture(&file, DATA_PORT, None).expect("read");
        assert!(
            report.block.is_some(),
            "the block passes its structural check"
        );
        assert!(report.calibration.is_none());
        // Every pass was tried: the read went to the end.
        assert_eq!(report.counts.packets, 3 * PACKETS_PER_BLOCK as u64);
        assert_eq!(report.counts.blocks, 3);
        assert_eq!(report.counts.rejected_blocks, 3);
        assert!(report.unit.is_some());
    }

    #[test]
    fn the_real_hdl32e_capture_has_no_status_cycle() {
        let file = PcapFile::open(HDL32E_PCAP).expect("open");
        let report = UnitReport::from_capture(&file, DATA_PORT, None).expect("read");
        // Its status bytes are constant factory values: no header, no block.
        assert!(report.unit.is_none());
        assert!(report.block.is_none());
        assert!(report.calibration.is_none());
        assert_eq!(
            report.counts,
            UnitReportCounts {
                datagrams: 84,
                packets: 84,
                ..UnitReportCounts::default()
            }
        );
    }
}
