"""The co-simulation engine: a multi-rate master on fmpy for any FMI 2.0 or 3.0 FMUs.

Timing, the FMU instances and their fast path, the recorder, the master
(one run object, one stepper per algorithm, its C hot loop in
``cosim/native/``) and the event actions.  It knows no study: the
hypersonic closed loop, its scenarios and results are :mod:`study`, its
campaigns :mod:`campaigns`.
"""
