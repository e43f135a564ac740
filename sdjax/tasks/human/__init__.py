"""sdjax.tasks.human: human pose / motion in scenes -- guidance objectives (A6-A8) and metrics."""

from sdjax.tasks.human.metrics import (
    apd,
    body_signed_distance,
    clean_contact_score,
    contact_score,
    diversity,
    non_collision_score,
    non_collision_sdf_score,
    penetration_depth,
    std_over_samples,
)
from sdjax.tasks.human.objectives import (
    HumanGuidanceWeights,
    collision_loss,
    collision_loss_batch,
    contact_loss,
    motion_objective,
    nearest_distance,
    nearest_vertex_signed_distance,
    pose_objective,
    scene_penetration_loss,
    smoothness_loss,
)

__all__ = ["HumanGuidanceWeights", "apd", "body_signed_distance", "clean_contact_score", "collision_loss",
           "collision_loss_batch", "contact_loss", "contact_score", "diversity", "motion_objective",
           "nearest_distance", "nearest_vertex_signed_distance", "non_collision_score", "non_collision_sdf_score",
           "penetration_depth", "pose_objective", "scene_penetration_loss", "smoothness_loss", "std_over_samples"]
