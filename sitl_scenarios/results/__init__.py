"""``uavf report``: the paper's results side by side with this implementation's, regenerated from code.

:mod:`~sitl_scenarios.results.cases` flies the paper's cases in fast time (the same scenario files as
``uavf sim`` / ``uavf run``), :mod:`~sitl_scenarios.results.planner_stats` measures the planners (Fig. 16
and the optimality distributions), :mod:`~sitl_scenarios.results.figures` draws the PNGs and
:mod:`~sitl_scenarios.results.document` writes ``docs/results.md`` from the collected numbers only: no
number in the document is typed by hand.
"""
