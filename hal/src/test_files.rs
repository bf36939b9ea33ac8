//! The real sensor files the unit tests read, all inside the repository (`hal/data/velodyne/`,
//! with their sources and licences in its README): one list, so a test can never reach for a
//! file outside the checkout.

/// Where the bundled data lives.
const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/velodyne");

/// The sztaki HDL-64E S2.1 db.xml.
pub const SZTAKI_XML: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/data/velodyne/64e_s2.1-sztaki.xml"
);
/// The same unit's ROS YAML.
pub const SZTAKI_YAML: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/data/velodyne/64e_s2.1-sztaki.yaml"
);
/// Another HDL-64E's ROS YAML.
pub const UTEXAS_YAML: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/velodyne/64e_utexas.yaml");
/// A real HDL-32E capture.
pub const HDL32E_PCAP: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/data/velodyne/hdl32e_real_capture.pcap"
);

#[test]
fn every_listed_file_is_in_the_checkout() {
    for path in [SZTAKI_XML, SZTAKI_YAML, UTEXAS_YAML, HDL32E_PCAP] {
        assert!(path.starts_with(DATA));
        assert!(std::path::Path::new(path).is_file(), "{path} is missing");
    }
}
