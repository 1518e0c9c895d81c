"""STL-PbRL core: reward-model ensemble, scripted teacher, buffers, query selection, self-learning,
phase schedule, and the trainer-facing facade `STLPbRL`. Pure torch, batched, device-agnostic.
Method-to-code map: docs/pbrl.md."""

from go1_stl.pbrl.buffers import BufferCfg, LabelledPairs, SegmentBatch, SegmentStore, TrajectoryRing
from go1_stl.pbrl.normalizer import NORMALIZATIONS, RunningMeanStd
from go1_stl.pbrl.query import SCHEMES, QueryCfg, disagreement_scores, entropy_scores, select_queries
from go1_stl.pbrl.reward_model import (
    LABEL_EQUAL,
    LABEL_SIGMA0,
    LABEL_SIGMA1,
    LABEL_SKIP,
    LABELS,
    RewardModel,
    RewardModelCfg,
    build_rm_input,
    preference_loss,
)
from go1_stl.pbrl.schedule import MODES, PHASE_NAMES, Phase, ScheduleCfg, phase_for
from go1_stl.pbrl.self_learning import SelfLearning, SelfLearningCfg, trajectory_fitness
from go1_stl.pbrl.stl import AnsweredQueries, STLPbRL, STLPbRLCfg
from go1_stl.pbrl.teacher import ScriptedTeacher, TeacherCfg

__all__ = [
    "AnsweredQueries",
    "BufferCfg",
    "LABELS",
    "LABEL_EQUAL",
    "LABEL_SIGMA0",
    "LABEL_SIGMA1",
    "LABEL_SKIP",
    "LabelledPairs",
    "MODES",
    "NORMALIZATIONS",
    "PHASE_NAMES",
    "Phase",
    "QueryCfg",
    "RewardModel",
    "RewardModelCfg",
    "RunningMeanStd",
    "SCHEMES",
    "STLPbRL",
    "STLPbRLCfg",
    "ScheduleCfg",
    "ScriptedTeacher",
    "SegmentBatch",
    "SegmentStore",
    "SelfLearning",
    "SelfLearningCfg",
    "TeacherCfg",
    "TrajectoryRing",
    "build_rm_input",
    "disagreement_scores",
    "entropy_scores",
    "phase_for",
    "preference_loss",
    "select_queries",
    "trajectory_fitness",
]
