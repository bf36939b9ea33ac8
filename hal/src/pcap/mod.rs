//! pcap capture files.
