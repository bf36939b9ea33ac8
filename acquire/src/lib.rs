//! The on-cart acquisition runtime (receive, timestamp, record, publish).
