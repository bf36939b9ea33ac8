//! Decode throughput on one thread: every data packet of a pcap, held in memory, decoded and
//! cut into scans (`ScanAssembler`, the path acquisition and fusion use), repeated; prints
//! points per second. `scripts/bench-decode` runs it beside velodyne-decoder on the same file.
//!
//! Usage: bench_decode PCAP CALIBRATION [REPEATS]

use std::time::Instant;

use hal::pcap::PcapFile;
use hal::velodyne::decode::PointDecoder;
use hal::velodyne::scan::{ScanAssembler, ScanConfig};
use hal::velodyne::{Calibration, Model, DATA_PORT};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        return Err("usage: bench_decode PCAP CALIBRATION [REPEATS]".into());
    }
    let repeats: usize = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(5);
    let calibration = Calibration::load(&args[2])?;
    let file = PcapFile::open(&args[1])?;
    let packets: Vec<Vec<u8>> = file
        .datagrams(Some(DATA_PORT))?
        .map(|d| d.payload.to_vec())
        .collect();

    // Scans: decode + cut, recycling point buffers as a long-running consumer would.
    let mut best_scans = f64::INFINITY;
    let mut points_per_pass = 0u64;
    for _ in 0..repeats {
        let mut assembler =
            ScanAssembler::new(Model::Hdl64eS2, &calibration, ScanConfig::default())?;
        let mut points = 0u64;
        let start = Instant::now();
        for packet in &packets {
            if let Some(scan) = assembler.push_bytes(packet)? {
                points += scan.points.len() as u64;
                assembler.recycle(scan.points);
            }
        }
        while let Some(scan) = assembler.finish() {
            points += scan.points.len() as u64;
        }
        best_scans = best_scans.min(start.elapsed().as_secs_f64());
        points_per_pass = points;
    }

    // Packets alone: the decoder into one reused buffer (the receive-side cost).
    let decoder = PointDecoder::new(Model::Hdl64eS2, &calibration)?;
    let mut buffer = Vec::with_capacity(384);
    let mut best_packets = f64::INFINITY;
    for _ in 0..repeats {
        let start = Instant::now();
        let mut points = 0u64;
        for packet in &packets {
            buffer.clear();
            points += decoder.decode_bytes(packet, &mut buffer)? as u64;
        }
        std::hint::black_box(points);
        best_packets = best_packets.min(start.elapsed().as_secs_f64());
    }
    // Packets into a scan-sized buffer (cleared every revolution's worth of packets): the
    // decoder's cost when its output does not stay in cache, without the scan bookkeeping.
    let mut scan_buffer = Vec::with_capacity(points_per_pass as usize / 50 + 1024);
    let packets_per_rev = 348;
    let mut best_buffered = f64::INFINITY;
    for _ in 0..repeats {
        let start = Instant::now();
        for chunk in packets.chunks(packets_per_rev) {
            scan_buffer.clear();
            for packet in chunk {
                decoder.decode_bytes(packet, &mut scan_buffer)?;
            }
            std::hint::black_box(scan_buffer.len());
        }
        best_buffered = best_buffered.min(start.elapsed().as_secs_f64());
    }
    println!(
        "truthcart scans:   {} packets, {} points, best of {repeats}: {:.4} s = {:.1} M points/s",
        packets.len(),
        points_per_pass,
        best_scans,
        points_per_pass as f64 / best_scans / 1e6
    );
    println!(
        "truthcart packets: best of {repeats}: {:.4} s = {:.1} M points/s",
        best_packets,
        points_per_pass as f64 / best_packets / 1e6
    );
    println!(
        "truthcart packets into scan-sized buffers: best of {repeats}: {:.4} s = {:.1} M points/s",
        best_buffered,
        points_per_pass as f64 / best_buffered / 1e6
    );
    println!(
        "RESULT truthcart_points_per_s {:.0}",
        points_per_pass as f64 / best_scans
    );
    Ok(())
}
