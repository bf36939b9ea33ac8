//! Replaying a capture file as a LIDAR packet source.

use std::net::SocketAddr;
use std::path::Path;

use super::reader::{Cursor, PcapFile, PcapReadError, PcapStats};
use crate::source::{LidarPacketMeta, LidarSource};

/// A [`LidarSource`] that replays the UDP datagrams of a pcap or pcapng file, as fast as the
/// caller asks for them, stamped with their capture timestamps.
///
/// Problems inside the file (foreign traffic, cut or corrupt records, a file cut short) are
/// never errors: they are skipped and counted in [`stats`](PcapLidarSource::stats), and the
/// stream ends (`Ok(None)`) at the last readable datagram.
#[derive(Debug)]
pub struct PcapLidarSource {
    file: PcapFile,
    dst_port: Option<u16>,
    cursor: Cursor,
}

impl PcapLidarSource {
    /// Opens a capture and replays the datagrams sent to `dst_port` (2368 for Velodyne data;
    /// `None` replays every UDP datagram).
    pub fn open(path: impl AsRef<Path>, dst_port: Option<u16>) -> Result<Self, PcapReadError> {
        Self::from_file(PcapFile::open(path)?, dst_port)
    }

    /// Replays an already opened capture.
    pub fn from_file(file: PcapFile, dst_port: Option<u16>) -> Result<Self, PcapReadError> {
        let cursor = Cursor::new(file.bytes(), file.path(), dst_port)?;
        Ok(PcapLidarSource {
            file,
            dst_port,
            cursor,
        })
    }

    /// What the replay has met so far (everything, once it has returned `Ok(None)`).
    pub fn stats(&self) -> &PcapStats {
        self.cursor.stats()
    }

    /// The capture being replayed.
    pub fn file(&self) -> &PcapFile {
        &self.file
    }

    /// The destination port being replayed, if filtered.
    pub fn dst_port(&self) -> Option<u16> {
        self.dst_port
    }

    /// Starts again from the first record, with fresh statistics (for looping replays).
    pub fn rewind(&mut self) -> Result<(), PcapReadError> {
        self.cursor = Cursor::new(self.file.bytes(), self.file.path(), self.dst_port)?;
        Ok(())
    }
}

impl LidarSource for PcapLidarSource {
    type Error = PcapReadError;

    fn next_packet(&mut self, buf: &mut [u8]) -> Result<Option<LidarPacketMeta>, Self::Error> {
        let Some(datagram) = self.cursor.next_datagram(self.file.bytes()) else {
            return Ok(None);
        };
        let n = datagram.payload.len().min(buf.len());
        buf[..n].copy_from_slice(&datagram.payload[..n]);
        Ok(Some(LidarPacketMeta {
            len: datagram.payload.len(),
            t_host_ns: datagram.t_ns,
            source: Some(SocketAddr::V4(datagram.src)),
            dst_port: datagram.dst.port(),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pcap::writer::{PcapWriter, PcapWriterOptions};
    use crate::velodyne::DATA_PORT;
    use std::net::{Ipv4Addr, SocketAddrV4};
    use std::path::PathBuf;

    fn real_capture() -> PathBuf {
        PathBuf::from(crate::test_files::HDL32E_PCAP)
    }

    #[test]
    fn replays_the_real_capture_data_stream() {
        let mut source = PcapLidarSource::open(real_capture(), Some(DATA_PORT)).unwrap();
        let file = PcapFile::open(real_capture()).unwrap();
        let reference = file.datagrams(Some(DATA_PORT)).unwrap();
        let mut buf = [0u8; 1500];
        let mut n = 0;
        for expected in reference {
            let meta = source.next_packet(&mut buf).unwrap().unwrap();
            assert_eq!(meta.len, 1206);
            assert_eq!(&buf[..meta.len], expected.payload);
            assert_eq!(meta.t_host_ns, expected.t_ns);
            assert_eq!(
                meta.source,
                Some(SocketAddr::V4(SocketAddrV4::new(
                    Ipv4Addr::new(192, 168, 1, 200),
                    2368
                )))
            );
            assert_eq!(meta.dst_port, DATA_PORT);
            n += 1;
        }
        assert_eq!(n, 84);
        assert_eq!(source.next_packet(&mut buf).unwrap(), None);
        assert_eq!(source.next_packet(&mut buf).unwrap(), None);
        assert_eq!(source.stats().udp_datagrams, 84);
        assert_eq!(source.stats().filtered_out, 16);

        source.rewind().unwrap();
        assert_eq!(source.stats().records, 0);
        // A short buffer gets the start of the payload; the length still says 1206.
        let mut short = [0u8; 100];
        let meta = source.next_packet(&mut short).unwrap().unwrap();
        assert_eq!(meta.len, 1206);
        assert_eq!(short[..2], [0xff, 0xee]);
    }

    #[test]
    fn a_recording_cut_short_replays_up_to_the_cut() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cut.pcap");
        let mut w = PcapWriter::create(&path, PcapWriterOptions::default()).unwrap();
        for i in 0..10u8 {
            w.write_payload(u64::from(i) * 1_000_000, &[i; 1206])
                .unwrap();
        }
        w.sync().unwrap();
        drop(w);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 500]).unwrap();

        let mut source = PcapLidarSource::open(&path, None).unwrap();
        let mut buf = [0u8; 2048];
        let mut seen = Vec::new();
        while let Some(meta) = source.next_packet(&mut buf).unwrap() {
            seen.push((meta.t_host_ns, buf[0]));
        }
        assert_eq!(seen.len(), 9);
        assert_eq!(seen[8], (8_000_000, 8));
        let cut_at = 24 + 9 * (16 + 1248);
        assert_eq!(source.stats().truncated_file, Some(cut_at as u64));
    }
}
