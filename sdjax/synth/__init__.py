"""sdjax.synth: DexGraspNet-style differentiable grasp energy, a batched, jitted annealing synthesizer, and the
physics-filtered dataset pipeline behind ``sdjax-synth``."""

from sdjax.synth._energy import (
    EnergyWeights,
    SynthHand,
    SynthObject,
    build_synth_hand,
    energy_terms,
    force_closure_energy,
    grasp_energy,
    synth_object,
)
from sdjax.synth._optimize import (
    SynthConfig,
    SynthResult,
    init_grasp,
    optimize_grasp,
    stack_objects,
    synthesize,
    synthesize_rows,
)
from sdjax.synth._pipeline import (
    PRESETS,
    SHORT_SCHEDULE,
    ObjectShard,
    PipelineConfig,
    load_shard,
    object_key,
    save_shard,
    settings_hash,
    shard_path,
)
from sdjax.synth._guide import ScoreObjective
from sdjax.synth._quality import SQUEEZE_FEATURES, batch_features, feature_names, grasp_features, uses_squeeze
from sdjax.synth._refine import RefineConfig, refine_energy, refine_grasp, refine_grasps
from sdjax.synth._scorer import GraspScorer, init_scorer, load_scorer, roc_auc, train_scorer
from sdjax.synth._rounds import candidate_keys, pipeline_synth_hand, shard_complete, synthesize_objects
from sdjax.synth._stats import dataset_statistics, grasp_penetration, grasp_penetration_sdf

__all__ = [
    "GraspScorer",
    "SQUEEZE_FEATURES",
    "ScoreObjective",
    "uses_squeeze",
    "batch_features",
    "feature_names",
    "grasp_features",
    "init_scorer",
    "load_scorer",
    "roc_auc",
    "train_scorer",
    "RefineConfig",
    "refine_energy",
    "refine_grasp",
    "refine_grasps",
    "PRESETS",
    "SHORT_SCHEDULE",
    "EnergyWeights",
    "ObjectShard",
    "PipelineConfig",
    "dataset_statistics",
    "grasp_penetration",
    "grasp_penetration_sdf",
    "load_shard",
    "object_key",
    "save_shard",
    "settings_hash",
    "shard_path",
    "candidate_keys",
    "pipeline_synth_hand",
    "shard_complete",
    "synthesize_objects",
    "SynthConfig",
    "SynthHand",
    "SynthObject",
    "SynthResult",
    "build_synth_hand",
    "energy_terms",
    "force_closure_energy",
    "grasp_energy",
    "init_grasp",
    "optimize_grasp",
    "synth_object",
    "stack_objects",
    "synthesize",
    "synthesize_rows",
]
