//! Star-vector frames: what a star tracker reports before any attitude is solved, and their
//! reduction by QUEST to the attitude frames the filters use.
//!
//! A frame holds up to [`MAX_STARS_PER_FRAME`] matched stars, each a measured body-frame unit
//! vector, its catalog (inertial) unit vector and its 1-sigma. [`solve`] turns it into a
//! [`StarFrame`] carrying the QUEST attitude and its per-axis 1-sigma (the square roots of the
//! diagonal of Shuster's covariance). A frame whose stars do not fix an attitude (fewer than
//! two usable, or collinear) becomes a blind frame with status `no_stars`: never a made-up
//! attitude. The simulator and the file reader both go through [`solve`], so a star-vector
//! file read back gives the simulator's attitude frames bit for bit.

use padstream_messages::StarStatus;

use crate::sensors::quest::{QuestError, StarObservation, quest};
use crate::telemetry::{StarFrame, StarMeasurement, StarReading};
use crate::time::MissionTime;

/// Most stars one frame may carry (the tracker's reporting limit and the file's column set).
pub const MAX_STARS_PER_FRAME: usize = 16;

/// One star-tracker frame as star vectors.
#[derive(Debug, Clone, PartialEq)]
pub struct StarVectorFrame {
    /// Time of validity (mission time).
    pub time: MissionTime,
    /// Per-stream sequence number; a dropout leaves a hole.
    pub seq: u64,
    /// The tracker's own status: `valid` when it reports stars, else why it is blind.
    pub status: StarStatus,
    /// The matched stars, at most [`MAX_STARS_PER_FRAME`]; empty when blind.
    pub stars: Vec<StarObservation>,
}

/// What became of a frame's stars.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solution {
    /// QUEST solved an attitude.
    Solved,
    /// The tracker itself reported the frame blind.
    Blind,
    /// The stars did not determine an attitude (too few or collinear).
    Unsolved(QuestError),
}

/// The attitude frame of `frame`, and whether QUEST solved it.
pub fn solve(frame: &StarVectorFrame) -> (StarFrame, Solution) {
    let blind = |status| StarFrame {
        time: frame.time,
        seq: frame.seq,
        reading: StarReading::Blind(status),
    };
    if !frame.status.is_valid() {
        return (blind(frame.status), Solution::Blind);
    }
    match quest(&frame.stars) {
        Ok(s) => (
            StarFrame {
                time: frame.time,
                seq: frame.seq,
                reading: StarReading::Valid(StarMeasurement {
                    attitude: s.attitude,
                    sigma_rad: s.sigma_rad,
                    stars: u16::try_from(s.stars).unwrap_or(u16::MAX),
                }),
            },
            Solution::Solved,
        ),
        Err(e) => (blind(StarStatus::NoStars), Solution::Unsolved(e)),
    }
}

/// Counts of what [`solve`] made of a run's frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct SolveCounts {
    /// Frames with a QUEST attitude.
    pub solved: u64,
    /// Frames the tracker reported blind.
    pub blind: u64,
    /// Frames with fewer than two usable stars.
    pub too_few_stars: u64,
    /// Frames whose stars were collinear.
    pub degenerate: u64,
}

impl SolveCounts {
    /// Counts one outcome.
    pub fn add(&mut self, s: Solution) {
        match s {
            Solution::Solved => self.solved += 1,
            Solution::Blind => self.blind += 1,
            Solution::Unsolved(QuestError::TooFewStars { .. }) => self.too_few_stars += 1,
            Solution::Unsolved(QuestError::Degenerate { .. }) => self.degenerate += 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::attitude::{attitude_error, attitude_matrix, rotq};

    fn frame(stars: Vec<StarObservation>) -> StarVectorFrame {
        StarVectorFrame {
            time: MissionTime(5),
            seq: 3,
            status: StarStatus::Valid,
            stars,
        }
    }

    fn star(q: &crate::attitude::Quat, r: Vector3<f64>) -> StarObservation {
        let r = r.normalize();
        StarObservation {
            body: attitude_matrix(q) * r,
            reference: r,
            sigma_rad: 1e-5,
        }
    }

    #[test]
    fn three_exact_stars_give_the_attitude_and_their_count() {
        let q = rotq(&Vector3::new(0.3, -1.1, 2.0));
        let f = frame(vec![
            star(&q, Vector3::new(1.0, 0.02, 0.01)),
            star(&q, Vector3::new(1.0, -0.03, 0.02)),
            star(&q, Vector3::new(1.0, 0.01, -0.04)),
        ]);
        let (out, how) = solve(&f);
        assert_eq!(how, Solution::Solved);
        assert_eq!((out.time, out.seq), (f.time, f.seq));
        let m = out.measurement().expect("solved");
        assert_eq!(m.stars, 3);
        // Exact vectors: the error is round-off.
        assert!(attitude_error(&m.attitude, &q).norm() < 1e-10);
        assert!(m.sigma_rad.iter().all(|s| *s > 0.0));
    }

    #[test]
    fn one_star_or_a_blind_tracker_is_no_attitude() {
        let q = rotq(&Vector3::new(0.1, 0.2, 0.3));
        let (out, how) = solve(&frame(vec![star(&q, Vector3::x())]));
        assert_eq!(out.status(), StarStatus::NoStars);
        assert!(matches!(
            how,
            Solution::Unsolved(QuestError::TooFewStars { usable: 1 })
        ));
        let mut sun = frame(Vec::new());
        sun.status = StarStatus::Sun;
        assert_eq!(solve(&sun), (sun_frame(&sun), Solution::Blind));
        let mut counts = SolveCounts::default();
        counts.add(how);
        counts.add(Solution::Blind);
        counts.add(Solution::Solved);
        assert_eq!(
            counts,
            SolveCounts {
                solved: 1,
                blind: 1,
                too_few_stars: 1,
                degenerate: 0
            }
        );
    }

    fn sun_frame(f: &StarVectorFrame) -> StarFrame {
        StarFrame {
            time: f.time,
            seq: f.seq,
            reading: StarReading::Blind(StarStatus::Sun),
        }
    }
}
