"""The hypersonic flight-control study on the engine of :mod:`cosim`.

The closed loop described once (:mod:`study.system`), the one list of its
signals, scenario and event files with their public reader, the runner, the
loop without FMI (:mod:`study.direct`), results, plots and the step-size
convergence.  Campaigns of runs are :mod:`campaigns`.
"""
