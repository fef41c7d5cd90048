#include "core/scene/frame_selection.h"

namespace don::scene {

std::vector<int> SelectFramesByMotion(const std::vector<geometry::RigidTransform>& X_WC,
                                      const FrameSelectionOptions& options) {
  std::vector<int> kept;
  if (X_WC.empty()) return kept;
  kept.push_back(0);
  for (int i = 1; i < static_cast<int>(X_WC.size()); ++i) {
    const geometry::RigidTransform& X_WLast = X_WC[kept.back()];
    if (geometry::TranslationBetween(X_WLast, X_WC[i]) >= options.min_translation_m ||
        geometry::RotationAngleBetween(X_WLast, X_WC[i]) >= options.min_rotation_rad) {
      kept.push_back(i);
    }
  }
  return kept;
}

}  // namespace don::scene
