"""surrogates: identified models of the cooling tower (neural, physics-informed, grey-box) and the surrogate env."""

from surrogates.checkpoint import load, save
from surrogates.greybox import GreyBox
from surrogates.metrics import HORIZONS_MIN, Evaluation, evaluate_on_frame, horizon_mae, soc_mae
from surrogates.models import (
    KINDS,
    LSTM,
    NN,
    HISTORY_MINUTES,
    Normalization,
    PhyLSTM_WF,
    PhyLSTM_WOF,
    PhyNN,
    SurrogateModel,
    make_model,
)
from surrogates.training import TrainingConfig, TrainingResult, fit, train_model

__all__ = ["GreyBox", "HISTORY_MINUTES", "HORIZONS_MIN", "KINDS", "LSTM", "NN", "Evaluation", "Normalization",
           "PhyLSTM_WF", "PhyLSTM_WOF", "PhyNN", "SurrogateModel", "TrainingConfig", "TrainingResult",
           "evaluate_on_frame", "fit", "horizon_mae", "load", "make_model", "save", "soc_mae", "train_model"]
