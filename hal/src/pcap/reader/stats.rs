//! [`PcapStats`]: everything the reader met in a capture, counted by kind.

use std::fmt;

/// What the reader met in a capture, by kind.
///
/// Every packet record lands in exactly one of `udp_datagrams`, `filtered_out`, `non_ip`,
/// `non_udp`, `fragments`, `truncated_records`, `malformed_headers`, `unsupported_link` and
/// `bad_records`, so they add up to `records`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PcapStats {
    /// Packet records read (pcap records; pcapng enhanced, simple and obsolete packet blocks).
    pub records: u64,
    /// UDP datagrams handed out (they passed the port filter).
    pub udp_datagrams: u64,
    /// Whole UDP datagrams to another destination port than the filter's.
    pub filtered_out: u64,
    /// Frames that do not carry IPv4: ARP, IPv6, LLDP, spanning tree...
    pub non_ip: u64,
    /// IPv4 packets that are not UDP (ICMP, TCP, IGMP...).
    pub non_udp: u64,
    /// IPv4 fragments: Velodyne datagrams are never fragmented, and these are not reassembled.
    pub fragments: u64,
    /// Records whose capture was cut short (captured length < wire length, e.g. a small
    /// snaplen) before the end of the UDP datagram.
    pub truncated_records: u64,
    /// Records whose link, IPv4 or UDP header is inconsistent (bad lengths, wrong version,
    /// too many VLAN tags), although the capture is complete.
    pub malformed_headers: u64,
    /// Handed-out datagrams whose IPv4 header checksum is wrong. They are still handed out:
    /// checksum offload on the capturing host makes captured checksums unreliable, so this is
    /// a hint, not a verdict.
    pub bad_ip_checksums: u64,
    /// Handed-out datagrams whose IPv4 total length claims more bytes than the (completely
    /// captured) frame holds, read by their UDP length instead. Every HDL-32E position packet
    /// does this: its firmware reuses the data packets' IPv4 header (total length 1234).
    pub ip_length_mismatches: u64,
    /// Records on a link type the reader does not take apart (see [`LinkType`](super::LinkType)).
    pub unsupported_link: u64,
    /// Container-level defects in one record: captured length above the wire length, a pcapng
    /// packet block naming an undeclared interface, or an unparseable packet block.
    pub bad_records: u64,
    /// pcapng blocks that carry no packet (section header, interface description, statistics,
    /// name resolution, custom blocks...).
    pub other_blocks: u64,
    /// Byte offset where the file ends mid-record, when it does (a recorder that died); all
    /// complete records before it were read.
    pub truncated_file: Option<u64>,
    /// Byte offset of a record or block whose framing is garbage (impossible length, pcapng
    /// length fields that disagree), after which the file cannot be followed; all records
    /// before it were read.
    pub corrupt_file: Option<u64>,
}

impl PcapStats {
    /// Packet records that were read but not handed out, whatever the reason.
    pub fn skipped(&self) -> u64 {
        self.records.saturating_sub(self.udp_datagrams)
    }

    /// Whether the whole file was read to its end (neither cut nor corrupt).
    pub fn read_to_end(&self) -> bool {
        self.truncated_file.is_none() && self.corrupt_file.is_none()
    }
}

impl fmt::Display for PcapStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} records: {} UDP datagrams handed out, {} other ports, {} non-IPv4, {} non-UDP, \
             {} fragments, {} truncated, {} malformed, {} unsupported link, {} bad records, \
             {} bad IPv4 checksums, {} IPv4 length mismatches, {} non-packet blocks",
            self.records,
            self.udp_datagrams,
            self.filtered_out,
            self.non_ip,
            self.non_udp,
            self.fragments,
            self.truncated_records,
            self.malformed_headers,
            self.unsupported_link,
            self.bad_records,
            self.bad_ip_checksums,
            self.ip_length_mismatches,
            self.other_blocks
        )?;
        if let Some(offset) = self.truncated_file {
            write!(f, "; file cut mid-record at byte {offset}")?;
        }
        if let Some(offset) = self.corrupt_file {
            write!(f, "; unreadable from byte {offset}")?;
        }
        Ok(())
    }
}
