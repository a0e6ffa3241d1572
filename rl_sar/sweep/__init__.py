"""Seeds x configurations on Ray: ``python -m rl_sar.sweep train|eval|report`` (the ``[sweep]`` extra).

- ``plan``: the trials (seeds x a grid of train.py / eval.py options) and ``sweep.json``; no Ray;
- ``runner``: one trial as an ordinary train.py / eval.py process, resumed from its own files;
- ``scheduler``: ray.init / shutdown and the trials as Ray tasks, retried when a worker dies;
- ``stats`` and ``report``: median, IQM and bootstrap intervals over seeds, the table and the figure.

Only ``scheduler`` imports Ray, and only when a sweep runs, so ``report`` and the rest of rl_sar work
without it.
"""
