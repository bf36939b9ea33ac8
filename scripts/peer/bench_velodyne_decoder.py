#!/usr/bin/env python3
"""velodyne-decoder's C++ ScanDecoder throughput on one thread, for scripts/bench-decode.

All data packets of the pcap are loaded into memory first, grouped into revolutions the way
its own StreamDecoder would hand them over (by azimuth wrap), and each revolution is decoded
with ScanDecoder.decode: the peer's equivalent of truthcart's decode + scan cutting.
"""
import argparse
import struct
import time

import velodyne_decoder as vd


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pcap", required=True)
    ap.add_argument("--calibration", required=True)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    config = vd.Config(model=vd.Model.HDL64E_S2, calibration=vd.Calibration.read(args.calibration))
    decoder = vd.ScanDecoder(config)
    scans, current, last_azimuth = [], vd.PacketVector(), None
    for stamp, data in vd.util.iter_pcap(args.pcap):
        if len(data) != vd.PACKET_SIZE:
            continue
        azimuth = struct.unpack_from("<H", data, 2)[0]
        if last_azimuth is not None and azimuth < last_azimuth and len(current):
            scans.append(current)
            current = vd.PacketVector()
        current.append(vd.VelodynePacket(stamp, data))
        last_azimuth = azimuth
    if len(current):
        scans.append(current)

    best, points = float("inf"), 0
    for _ in range(args.repeats):
        start = time.perf_counter()
        n = 0
        for packets in scans:
            _stamp, cloud = decoder.decode(packets)
            n += len(cloud)
        best = min(best, time.perf_counter() - start)
        points = n
    packets = sum(len(s) for s in scans)
    print(
        f"velodyne-decoder:  {packets} packets, {points} points, best of {args.repeats}: "
        f"{best:.4f} s = {points / best / 1e6:.1f} M points/s"
    )
    print(f"RESULT velodyne_decoder_points_per_s {points / best:.0f}")


if __name__ == "__main__":
    main()
