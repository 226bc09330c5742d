//! Owns what makes a piece printable: overhang area for a build direction, the best
//! stable print pose, and placement on the bed.
//!
//! Knows nothing of the search.
