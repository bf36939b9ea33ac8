//! The classic libpcap container: its file header, then records of a 16-byte header and the
//! captured bytes, in either byte order, with microsecond or nanosecond timestamps.

use std::borrow::Cow;
use std::path::Path;

use pcap_file::pcap::PcapParser;
use pcap_file::{Endianness, PcapError, TsResolution};

use super::{read_u32, Container, Cursor, LinkType, PcapReadError, UdpDatagram};

/// Libpcap's own bound on a record's captured length (its `MAXIMUM_SNAPLEN`): a record header
/// claiming more than this (or the file's snaplen, if larger) is garbage, not a cut file.
const MAX_PLAUSIBLE_RECORD_LEN: u32 = 262_144;

/// Reads the file header (the byte order and resolution `sniff_format` found in the magic are
/// `nanosecond` and `big_endian`): the container state, and the offset of the first record.
pub(super) fn read_file_header(
    bytes: &[u8],
    origin: &Path,
    nanosecond: bool,
    big_endian: bool,
) -> Result<(Container, usize), PcapReadError> {
    let (rest, parser) = PcapParser::new(bytes).map_err(|e| PcapReadError::BadHeader {
        path: origin.to_path_buf(),
        format: "pcap",
        reason: e.to_string(),
    })?;
    let header = parser.header();
    // pcap-file derives these from the magic, exactly as `sniff_format` did.
    debug_assert_eq!(nanosecond, header.ts_resolution == TsResolution::NanoSecond);
    let link = LinkType::from_linktype(u32::from(header.datalink));
    let offset = bytes.len() - rest.len();
    Ok((
        Container::Pcap {
            parser,
            link,
            nanosecond,
            big_endian,
            max_record_len: header.snaplen.max(MAX_PLAUSIBLE_RECORD_LEN),
        },
        offset,
    ))
}

impl Cursor {
    /// Reads one classic pcap record; `Some` if it held a datagram to hand out.
    pub(super) fn next_pcap_record<'a>(
        &mut self,
        bytes: &'a [u8],
        rest: &'a [u8],
        record_offset: usize,
    ) -> Option<UdpDatagram<'a>> {
        let Container::Pcap {
            parser,
            link,
            nanosecond,
            big_endian,
            max_record_len,
        } = &self.container
        else {
            return None;
        };
        let (link, nanosecond, big_endian, max_record_len) =
            (*link, *nanosecond, *big_endian, *max_record_len);
        match parser.next_raw_packet(rest) {
            Ok((remainder, raw)) => {
                self.offset = bytes.len() - remainder.len();
                self.stats.records += 1;
                let Cow::Borrowed(frame) = raw.data else {
                    // pcap-file borrows from the slice it is given; an owned copy would mean
                    // its behaviour changed, and the record cannot be handed out zero-copy.
                    self.stats.bad_records += 1;
                    return None;
                };
                if raw.incl_len > raw.orig_len {
                    self.stats.bad_records += 1;
                    log::debug!(
                        "{}: record {} at byte {record_offset}: captured length {} above wire \
                         length {}",
                        self.origin.display(),
                        self.stats.records - 1,
                        raw.incl_len,
                        raw.orig_len
                    );
                    return None;
                }
                // No range check on the fraction: libpcap does none, and a fraction of
                // exactly one second (a rounding bug in some writers) still means a time.
                let frac_ns = if nanosecond {
                    u64::from(raw.ts_frac)
                } else {
                    u64::from(raw.ts_frac) * 1_000
                };
                let t_ns = u64::from(raw.ts_sec) * 1_000_000_000 + frac_ns;
                let cut = raw.incl_len < raw.orig_len;
                self.hand_out(link, frame, cut, t_ns, record_offset)
            }
            Err(PcapError::IncompleteBuffer) => {
                // A cut file, unless the record header claims a length no capture has: then
                // the bytes are garbage and the "cut" is a symptom.
                let incl_len = read_u32(
                    rest,
                    8,
                    if big_endian {
                        Endianness::Big
                    } else {
                        Endianness::Little
                    },
                );
                match incl_len {
                    Some(len) if len > max_record_len => {
                        self.corrupt(record_offset, "record header claims an impossible length")
                    }
                    _ => self.truncated(record_offset),
                }
                None
            }
            Err(e) => {
                self.corrupt(record_offset, &e.to_string());
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pcap::reader::test_support::{
        assert_partition, frame, pcap_record, read_all, real_capture, velodyne_traffic, write_pcap,
        Sent, MEM,
    };
    use crate::pcap::reader::{CaptureFormat, CaptureReader};
    use crate::pcap::writer::TimestampResolution;
    use pcap_file::pcap::{PcapHeader, PcapPacket, PcapWriter as RawPcapWriter};
    use std::time::Duration;

    #[test]
    fn written_payloads_read_back_identical_in_both_resolutions() {
        let sent = velodyne_traffic(48);
        let bytes = write_pcap(&sent, TimestampResolution::Nanosecond);
        let (got, stats) = read_all(&bytes, None);
        assert_eq!(got, sent);
        assert_eq!(stats.records, 48);
        assert_eq!(stats.udp_datagrams, 48);
        assert_eq!(stats.bad_ip_checksums, 0);
        assert!(stats.read_to_end());
        assert_partition(&stats);

        let bytes = write_pcap(&sent, TimestampResolution::Microsecond);
        let reader = CaptureReader::new(&bytes, Path::new(MEM), None).unwrap();
        assert_eq!(
            reader.format(),
            CaptureFormat::Pcap {
                nanosecond: false,
                big_endian: false
            }
        );
        let (got, _) = read_all(&bytes, None);
        let truncated: Vec<Sent> = sent
            .iter()
            .map(|s| Sent {
                t_ns: s.t_ns / 1_000 * 1_000,
                ..s.clone()
            })
            .collect();
        assert_eq!(got, truncated);
    }

    #[test]
    fn classic_pcap_in_both_byte_orders_and_resolutions() {
        let sent = velodyne_traffic(9);
        for endianness in [Endianness::Big, Endianness::Little] {
            for ts_resolution in [TsResolution::MicroSecond, TsResolution::NanoSecond] {
                let header = PcapHeader {
                    endianness,
                    ts_resolution,
                    ..PcapHeader::default()
                };
                let mut w = RawPcapWriter::with_header(Vec::new(), header).unwrap();
                for s in &sent {
                    let f = frame(s);
                    w.write_packet(&PcapPacket::new(
                        Duration::from_nanos(s.t_ns),
                        f.len() as u32,
                        &f,
                    ))
                    .unwrap();
                }
                let bytes = w.into_writer();
                let reader = CaptureReader::new(&bytes, Path::new(MEM), None).unwrap();
                assert_eq!(
                    reader.format(),
                    CaptureFormat::Pcap {
                        nanosecond: ts_resolution == TsResolution::NanoSecond,
                        big_endian: endianness == Endianness::Big
                    }
                );
                let (got, stats) = read_all(&bytes, None);
                assert_eq!(stats.udp_datagrams, 9, "{endianness:?} {ts_resolution:?}");
                for (g, s) in got.iter().zip(&sent) {
                    let t = if ts_resolution == TsResolution::MicroSecond {
                        s.t_ns / 1_000 * 1_000
                    } else {
                        s.t_ns
                    };
                    assert_eq!(g.t_ns, t);
                    assert_eq!((g.src, g.dst), (s.src, s.dst));
                    assert_eq!(g.payload, s.payload);
                }
            }
        }
    }

    #[test]
    fn a_file_cut_anywhere_yields_every_complete_record_before_the_cut() {
        let sent: Vec<Sent> = velodyne_traffic(6)
            .into_iter()
            .map(|s| Sent {
                payload: s.payload[..30].to_vec(),
                ..s
            })
            .collect();
        let bytes = write_pcap(&sent, TimestampResolution::Nanosecond);
        // Where each record starts, and the end.
        let record_len = 16 + 42 + 30;
        let boundaries: Vec<usize> = (0..=sent.len()).map(|i| 24 + i * record_len).collect();
        for cut in 24..bytes.len() {
            let (got, stats) = read_all(&bytes[..cut], None);
            let complete = boundaries
                .iter()
                .filter(|&&b| b + record_len <= cut)
                .count();
            assert_eq!(got, sent[..complete], "cut at {cut}");
            if boundaries.contains(&cut) {
                assert!(stats.read_to_end(), "cut at {cut}");
            } else {
                assert_eq!(stats.truncated_file, Some(boundaries[complete] as u64));
            }
            assert_eq!(stats.corrupt_file, None);
        }
        for cut in 0..24 {
            let err = CaptureReader::new(&bytes[..cut], Path::new(MEM), None).unwrap_err();
            assert!(matches!(err, PcapReadError::TooShort { len, .. } if len == cut));
        }
    }

    #[test]
    fn a_cut_real_capture() {
        let real = std::fs::read(real_capture()).unwrap();
        let (all, _) = read_all(&real, None);
        // (cut, complete records before it, where the cut record starts); 1288 is exactly the
        // end of the first record (24 + 16 + 1248), so nothing is cut there.
        for (cut, complete, cut_record) in [
            (25, 0, Some(24)),
            (40, 0, Some(24)),
            (1000, 0, Some(24)),
            (1288, 1, None),
            (1289, 1, Some(1288)),
            (real.len() - 1, 99, Some(real.len() as u64 - 16 - 1248)),
        ] {
            let (got, stats) = read_all(&real[..cut], None);
            assert_eq!(got[..], all[..complete], "cut at {cut}");
            assert_eq!(stats.truncated_file, cut_record, "cut at {cut}");
        }
    }

    #[test]
    fn garbage_record_lengths_are_corruption_not_truncation() {
        let sent = velodyne_traffic(3);
        let mut bytes = write_pcap(&sent, TimestampResolution::Nanosecond);
        let at = bytes.len();
        bytes.extend(pcap_record(0, &[0; 64], 64));
        bytes[at + 8..at + 12].copy_from_slice(&0x7fff_0000u32.to_le_bytes());
        let (got, stats) = read_all(&bytes, None);
        assert_eq!(got, sent);
        assert_eq!(stats.corrupt_file, Some(at as u64));
        assert_eq!(stats.truncated_file, None);
    }
}
