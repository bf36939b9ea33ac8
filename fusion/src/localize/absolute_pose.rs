//! The correspondences the absolute-pose stage takes (PnP in RANSAC, refinement and
//! covariance are the pose branch's; on merge, its `absolute_pose.rs` replaces this file,
//! which holds only the two types the matching stage produces, under the agreed names).

/// One 2D-3D correspondence of a query image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// In the query image, distorted, OpenCV pixel convention ((0, 0) = centre of the
    /// top-left pixel).
    pub pixel: [f64; 2],
    /// Metres, in the environment frame E.
    pub point_e: [f64; 3],
    /// Where the 3D point came from.
    pub origin: CorrespondenceOrigin,
}

/// Where a correspondence's 3D point came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CorrespondenceOrigin {
    /// A keypoint of a database image with a LIDAR point.
    Feature {
        /// Index into the localization index's images.
        image: u32,
    },
    /// A corner of an ArUco marker.
    MarkerCorner {
        /// The marker's dictionary ID.
        marker: u32,
        /// The corner, in OpenCV's order (0 top-left, clockwise as printed).
        corner: u8,
    },
}
