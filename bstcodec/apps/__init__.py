"""The applications on top of the library: the ``bstc`` command and its parts.

=====================  ===============================================================
module                 holds
=====================  ===============================================================
``cli``                the ``bstc`` argument parser, the commands, exit statuses;
                       the top floor: nothing imports it
``jobs``               one file's encode or decode, atomic (single file and batch)
``batch``              many files in parallel processes, resumable; the batch API
``batch_plan``         the files that inputs name, each paired with its output
``batch_report``       each file's result, the progress bar, the summary tables
``info``               what a ``.bst`` holds, chunk by chunk (``bstc info``)
``study``              ``bstc study``: runs the paper's experiments, writes the report
``study_experiments``  the experiments on one recording: the numbers, no files
``study_report``       the study's tables: ``summary.json``, CSV, ``summary.md``
``study_figures``      the study's figures (matplotlib, only when drawn)
``view``, ``plot``     the HTML player and the error figures
``allocator``          returning freed memory to the system in long runs
=====================  ===============================================================
"""

#: The program name in messages.
PROG = "bstc"
