#pragma once
// Channels an import may lack, derived from the motion, and flagged as derived on the clip
// (DESIGN.md §7). Derived accelerations lack the impact transients real IMUs measure
// (§3.9, §4.4), which is why the flag travels with the clip.
#include "data/clip.h"

namespace diva::data {

// Free acceleration of every sensor from central second differences of its segment's
// position (one-sided at the ends), m/s^2. Adds Head, LeftHand, RightHand when absent.
void derive_free_acc(Clip& clip);
// Foot contacts (and heel/toe) from height above the clip's ground and speed: a foot
// point is in contact when it is within 4 cm of the ground level (the 2nd percentile of
// its height) and moves slower than 0.3 m/s.
void derive_contacts(Clip& clip);

}  // namespace diva::data
