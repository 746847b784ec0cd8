"""The applications on top of the library: the ``bstc`` command and its parts.

==================  ===========================================================
module              holds
==================  ===========================================================
``cli``             the ``bstc`` argument parser, the commands, exit statuses;
                    the top floor: nothing imports it
``jobs``            one file's encode or decode, atomic (single file and batch)
``batch``           many files in parallel processes, resumable
``info``            what a ``.bst`` holds, chunk by chunk (``bstc info``)
``study``           the paper's experiments (``bstc study``)
``view``, ``plot``  the HTML player and the error figures
``allocator``       returning freed memory to the system in long runs
==================  ===========================================================
"""

#: The program name in messages.
PROG = "bstc"
