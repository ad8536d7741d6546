"""The engine: one loop that steps the actors of a run, read -> compute -> apply -> step.

Its configuration, the actors built from it, the compiled step and the groups of rows that
take it, the watchdog, what a run logs and the metrics over it. Imports
:mod:`telehaptic_mj.devices`, :mod:`telehaptic_mj.world`, :mod:`telehaptic_mj.control` and
the ground floor (:mod:`telehaptic_mj.backend` among it).
"""
