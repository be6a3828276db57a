"""The results of a run, in one place: metrics.json, figures, comparison.md, Table II.

From its record (:mod:`.results` ``write_results``, :mod:`.experiment` ``write_system_results``,
:mod:`.metrics` ``method_metrics``) or from its folder (:func:`.results.rebuild`, also
``wpl-mbd report``); :mod:`.session` runs one run into one folder and ends in them.
Below: ``wpl_mbd.runs`` (the folder's storage), ``wpl_mbd.evaluation`` (the metrics' maths).
"""
