#!/usr/bin/env python3
"""Decode a Velodyne pcap with velodyne-decoder (the peer) and write its points per packet.

truthcart's peer test compares its own decoder against velodyne-decoder 3.1.0 point by point.
Each data packet is decoded on its own with `ScanDecoder`, so points pair up by
(packet index, ring, firing time) without depending on how either side cuts scans.

Output: a little-endian float64 binary file, 8 columns per point:
    packet_index, ring, time_s (relative to the packet's device stamp), x, y, z, intensity,
    device_stamp_s
in velodyne-decoder's own frame (x forward, y left, z up); the test rotates it into ours.
"""
import argparse
import sys

import numpy as np
import velodyne_decoder as vd



def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pcap", required=True)
    ap.add_argument("--model", required=True, help="velodyne_decoder.Model name, e.g. HDL64E_S2")
    ap.add_argument(
        "--calibration",
        help="ROS YAML calibration, or 'stream' to recover it from the HDL-64E status bytes "
        "with velodyne-decoder's own extractor (proves our status cycle reads as a real unit's)",
    )
    ap.add_argument("--out", required=True)
    args = ap.parse_args()

    config = vd.Config(model=getattr(vd.Model, args.model))
    if args.calibration == "stream":
        model, calibration = vd.hdl64e.read_calibration_from_pcap(args.pcap)
        print(f"velodyne-decoder: calibration recovered from the stream, model {model}", file=sys.stderr)
        config.calibration = calibration
    elif args.calibration:
        config.calibration = vd.Calibration.read(args.calibration)
    # No range filter beyond the sensor's own: the test compares every return both decode.
    decoder = vd.ScanDecoder(config)
    rows = []
    index = -1
    for host_stamp, data in vd.util.iter_pcap(args.pcap):
        if len(data) != vd.PACKET_SIZE:
            continue
        index += 1
        packets = vd.PacketVector()
        packets.append(vd.VelodynePacket(host_stamp, data))
        stamp, points = decoder.decode(packets)
        if points is None or len(points) == 0:
            continue
        n = len(points)
        block = np.empty((n, 8), dtype=np.float64)
        block[:, 0] = index
        block[:, 1] = points[:, vd.PointField.ring]
        block[:, 2] = points[:, vd.PointField.time]
        block[:, 3] = points[:, vd.PointField.x]
        block[:, 4] = points[:, vd.PointField.y]
        block[:, 5] = points[:, vd.PointField.z]
        block[:, 6] = points[:, vd.PointField.intensity]
        block[:, 7] = stamp.device
        rows.append(block)
    out = np.concatenate(rows) if rows else np.empty((0, 8))
    out.astype("<f8").tofile(args.out)
    print(f"velodyne-decoder: {index + 1} packets, {len(out)} points", file=sys.stderr)


if __name__ == "__main__":
    main()
