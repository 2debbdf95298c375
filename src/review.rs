//! Reviewing labels: the accept / reject verdict stored in the label file, and the
//! life of machine-made regions (`source: "model:<name>"`) until a labeler edits
//! or accepts them.

use crate::formats::label_file::{LabelFile, Region, ReviewStatus};
use std::time::{SystemTime, UNIX_EPOCH};

/// The `source` of regions made by model `name`.
pub fn model_source(name: &str) -> String {
    format!("model:{name}")
}

/// Records a reviewer's verdict on the whole label; an empty comment is stored as none.
pub fn set_review(labels: &mut LabelFile, status: ReviewStatus, reviewer: &str, comment: &str, time: String) {
    let review = &mut labels.review;
    review.status = status;
    review.reviewer = Some(reviewer.trim().to_string()).filter(|r| !r.is_empty());
    review.comment = Some(comment.trim().to_string()).filter(|c| !c.is_empty());
    review.time = Some(time);
}

pub fn is_machine_made(region: &Region) -> bool {
    region.source.is_some()
}

/// Marks the machine-made region with `id` (all of them when `None`) as the
/// labeler's own; returns how many changed.
pub fn accept_machine_regions(labels: &mut LabelFile, id: Option<u64>) -> usize {
    let mut accepted = 0;
    for region in labels.regions.iter_mut().filter(|r| is_machine_made(r) && id.is_none_or(|id| r.id == id)) {
        region.source = None;
        accepted += 1;
    }
    accepted
}

/// A machine-made region whose shape or class a labeler changed is theirs now:
/// clears `source` on every region that differs from its version in `before`.
pub fn adopt_edited_regions(before: &[Region], labels: &mut LabelFile) {
    for region in labels.regions.iter_mut().filter(|r| is_machine_made(r)) {
        let edited = before.iter().find(|b| b.id == region.id).is_some_and(|b| b.points != region.points || b.class != region.class);
        if edited {
            region.source = None;
        }
    }
}

/// `time` as an RFC 3339 UTC timestamp, to the second (`2025-01-31T12:00:00Z`).
pub fn rfc3339(time: SystemTime) -> String {
    let seconds = time.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs()) as i64;
    let (days, of_day) = (seconds.div_euclid(86_400), seconds.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let day_of_era = z.rem_euclid(146_097);
    let year_of_era = (day_of_era - day_of_era / 1460 + day_of_era / 36_524 - day_of_era / 146_096) / 365;
    let day_of_year = day_of_era - (365 * year_of_era + year_of_era / 4 - year_of_era / 100);
    let mp = (5 * day_of_year + 2) / 153;
    let day = day_of_year - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = year_of_era + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z", of_day / 3600, of_day / 60 % 60, of_day % 60)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn timestamps_are_rfc3339_utc() {
        assert_eq!(rfc3339(UNIX_EPOCH), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339(UNIX_EPOCH + Duration::from_secs(951_782_400 + 3_723)), "2000-02-29T01:02:03Z");
        assert_eq!(rfc3339(UNIX_EPOCH + Duration::from_secs(1_735_689_599)), "2024-12-31T23:59:59Z");
    }

    #[test]
    fn review_and_machine_regions() {
        let mut labels = LabelFile::new("../images/a.png", 10, 10);
        set_review(&mut labels, ReviewStatus::Accepted, " ana ", "  ", "t".into());
        assert_eq!(labels.review.reviewer.as_deref(), Some("ana"));
        assert_eq!(labels.review.comment, None);
        let square = vec![[0.0, 0.0], [4.0, 0.0], [4.0, 4.0]];
        for _ in 0..3 {
            labels.push_region("parking_slot", square.clone());
            labels.regions.last_mut().unwrap().source = Some(model_source("m"));
        }
        let before = labels.regions.clone();
        labels.regions[0].points[0] = [1.0, 0.0];
        adopt_edited_regions(&before, &mut labels);
        assert_eq!(labels.regions.iter().filter(|r| is_machine_made(r)).count(), 2);
        let second = labels.regions[1].id;
        assert_eq!(accept_machine_regions(&mut labels, Some(second)), 1);
        assert_eq!(accept_machine_regions(&mut labels, None), 1);
        assert!(labels.regions.iter().all(|r| !is_machine_made(r)));
    }
}
