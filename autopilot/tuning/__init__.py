"""Tuning from data: identify the boat from a manoeuvre, design both PIDs for it.

Pure: arrays in (`Series`), results out. `propose` is the whole path from a
manoeuvre to proposed gains; `python -m autopilot.tune LOG` wraps it with a
log reader (`read_tlog`), a report and a plot.
"""

from autopilot.tuning.design import Gains, LoopDesign, Plant, Prediction, Targets, design_loop
from autopilot.tuning.first_order import FirstOrderFit, FirstOrderModel, fit_first_order
from autopilot.tuning.heading import HeadingModel, SpeedBinFit, identify_heading
from autopilot.tuning.logdata import LogData, LogDataError, Recorder, read_tlog
from autopilot.tuning.loop_sim import HeadingStep, StepRun
from autopilot.tuning.proposal import Proposal, TuneSettings, propose
from autopilot.tuning.quality import FitIssue
from autopilot.tuning.series import Segment, Series
from autopilot.tuning.speed import QuadraticFit, SpeedModel, identify_speed

__all__ = [
    "FirstOrderFit",
    "FirstOrderModel",
    "FitIssue",
    "Gains",
    "HeadingModel",
    "HeadingStep",
    "LogData",
    "LogDataError",
    "LoopDesign",
    "Plant",
    "Prediction",
    "Proposal",
    "QuadraticFit",
    "Recorder",
    "Segment",
    "Series",
    "SpeedBinFit",
    "SpeedModel",
    "StepRun",
    "Targets",
    "TuneSettings",
    "design_loop",
    "fit_first_order",
    "identify_heading",
    "identify_speed",
    "propose",
    "read_tlog",
]
