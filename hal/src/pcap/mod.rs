//! pcap capture files: reading Velodyne UDP datagrams out of them, writing recordings into
//! them, and replaying them as a [`LidarSource`](crate::source::LidarSource).
//!
//! - [`framing`]: smoltcp-style views of the Ethernet / 802.1Q / Linux cooked (SLL, SLL2) /
//!   IPv4 / UDP headers around a payload, and [`UdpFrameRepr`] to emit them.
//! - [`reader`]: [`PcapFile`] maps a pcap or pcapng file and yields zero-copy
//!   [`UdpDatagram`]s, counting everything it skips in [`PcapStats`].
//! - [`writer`]: [`PcapWriter`] records payloads as classic pcap with synthesized headers,
//!   buffered, with explicit flush and fsync.
//! - [`source`]: [`PcapLidarSource`], a capture's datagrams to one port as a LIDAR source.
//!
//! The pcap and pcapng containers themselves are parsed and written by the `pcap-file`
//! crate; the modules say where and why they step around it.

pub mod framing;
pub mod reader;
pub mod source;
pub mod writer;

pub use framing::{FrameError, MacAddr, UdpFrameRepr};
pub use reader::{
    CaptureFormat, CaptureReader, LinkType, PcapFile, PcapReadError, PcapStats, UdpDatagram,
};
pub use source::PcapLidarSource;
pub use writer::{PcapWriteError, PcapWriter, PcapWriterOptions, TimestampResolution};
