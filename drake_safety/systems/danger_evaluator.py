"""DangerEvaluator: robot state + perceived SphereSet -> DangerReport (eqs 1-6 per critical point).

A thin system around ``DangerEvaluation``, for a diagram of your own that needs the danger index
of some state (the safety diagram evaluates inside its SafetyPlanner, which needs the numbers
in the same tick). Given ``active_modes``, the system reads a ``mode`` input (e.g. the safety
diagram's exported mode) and, in any other mode, reports no critical points instead of
evaluating.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_safety.core.spheres import SphereSet
from drake_safety.danger_evaluation import (
    DangerEvaluation,
    DangerReport,
    SplitDangerSummary,
    WriteDangerSummary,
)


class DangerEvaluator(LeafSystem):
    """Input ports: ``state`` ([q; qdot], 2n), ``obstacles`` (SphereSet).
    Output ports: ``report`` (DangerReport), ``max_danger_index`` (1), ``min_distance`` (1, the
    smallest critical-point distance as perceived; 1e3 m with no obstacles), and per obstacle
    id 0..num_obstacles-1: ``obstacle_danger_index`` (the largest DI over the links' critical
    points on that obstacle; 0 when it is not seen) and ``obstacle_region`` (the ISO/TS 15066
    body-region code of that worst point; -1 while that DI is 0 or the obstacle is no
    person), so a log says which part of which person was in danger."""

    def __init__(self, evaluation: DangerEvaluation, num_obstacles: int = 1,
                 active_modes: tuple[int, ...] | None = None):
        """Args:
            evaluation: the DangerEvaluation to run (this system's own instance).
            num_obstacles: obstacle ids 0..num_obstacles-1 get per-obstacle outputs.
            active_modes: None: evaluate on every call. Otherwise declare an input port
                ``mode`` (the safety planner's, 1) and evaluate only while its value is one
                of these; other modes give an empty, valid report (max DI 0).
        """
        super().__init__()
        self._evaluation = evaluation
        n = evaluation.nv
        self._nq = evaluation.nq
        self.state_input = self.DeclareVectorInputPort("state", evaluation.nq + n)
        self.obstacles_input = self.DeclareAbstractInputPort(
            "obstacles", AbstractValue.Make(SphereSet.empty()))
        self._active_modes = None if active_modes is None else frozenset(map(int, active_modes))
        self.mode_input = (None if active_modes is None
                           else self.DeclareVectorInputPort("mode", 1))
        self.report_output = self.DeclareAbstractOutputPort(
            "report", lambda: AbstractValue.Make(DangerReport.empty(n)), self._calc_report,
            prerequisites_of_calc={self.all_input_ports_ticket(), self.time_ticket()})
        self.max_danger_index_output = self.DeclareVectorOutputPort(
            "max_danger_index", 1, self._calc_max,
            prerequisites_of_calc={self.report_output.cache_entry().ticket()})
        self.min_distance_output = self.DeclareVectorOutputPort(
            "min_distance", 1, self._calc_min_distance,
            prerequisites_of_calc={self.report_output.cache_entry().ticket()})
        self._k = max(int(num_obstacles), 1)
        self.obstacle_danger_output = self.DeclareVectorOutputPort(
            "obstacle_danger_index", self._k, self._calc_obstacle_danger,
            prerequisites_of_calc={self.report_output.cache_entry().ticket()})
        self.obstacle_region_output = self.DeclareVectorOutputPort(
            "obstacle_region", self._k, self._calc_obstacle_region,
            prerequisites_of_calc={self.report_output.cache_entry().ticket()})
        # All of the above in one vector, for a logger: one Python call per tick, not four.
        self.summary_output = self.DeclareVectorOutputPort(
            "summary", 2 + 2 * self._k, self._calc_summary,
            prerequisites_of_calc={self.report_output.cache_entry().ticket()})

    def split_summary(self, summary) -> dict:
        """The ``summary`` port's pieces (one vector, or a (T, 2 + 2K) log of them) by the
        names of the ports they copy (SplitDangerSummary)."""
        return SplitDangerSummary(summary)

    @property
    def evaluation(self) -> DangerEvaluation:
        """The evaluation this system wraps (its plant, spheres and parameters)."""
        return self._evaluation

    def _calc_report(self, context, output):
        if self._active_modes is not None and \
                int(round(self.mode_input.Eval(context)[0])) not in self._active_modes:
            output.set_value(DangerReport.empty(self._evaluation.nv, context.get_time(),
                                                self._evaluation.link_names))
            return
        x = self.state_input.Eval(context)
        obstacles = self.obstacles_input.Eval(context)
        output.set_value(self._evaluation.evaluate(x[: self._nq], x[self._nq:], obstacles,
                                                   context.get_time()))

    def _calc_max(self, context, output: BasicVector):
        output.SetAtIndex(0, self.report_output.Eval(context).max_di)

    def _calc_min_distance(self, context, output: BasicVector):
        output.SetAtIndex(0, min(self.report_output.Eval(context).min_distance, 1e3))

    def _summary_of(self, context) -> np.ndarray:
        """[max DI, min distance, DI per obstacle, region per obstacle] of the report
        (WriteDangerSummary, the layout the safety planner logs too)."""
        out = np.empty(2 + 2 * self._k)
        WriteDangerSummary(self.report_output.Eval(context), out)
        return out

    def _worst_per_obstacle(self, report: DangerReport):
        """(DI, region) of the worst critical point per obstacle id 0..k-1."""
        out = np.empty(2 + 2 * self._k)
        WriteDangerSummary(report, out)
        return out[2:2 + self._k], out[2 + self._k:]

    def _calc_summary(self, context, output: BasicVector):
        output.SetFromVector(self._summary_of(context))

    def _calc_obstacle_danger(self, context, output: BasicVector):
        output.SetFromVector(self._summary_of(context)[2:2 + self._k])

    def _calc_obstacle_region(self, context, output: BasicVector):
        output.SetFromVector(self._summary_of(context)[2 + self._k:])
