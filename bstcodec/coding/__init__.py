"""The entropy coder: integers in, bytes out, and back.

==================  ===========================================================
module              holds
==================  ===========================================================
``entropy``         tokens and extra bits, the frozen token tables, rANS streams
``tablemodel``      which table codes each coefficient (band, ratio, offset)
``channels``        lossless or bounded-error coding of sampled channels:
                    analogs, point residuals, camera masks
``kernels``         the compiled (numba) loops of the above, loaded only on
                    the paths that run them
``jit``             numba itself: imported without scipy, ``compiled`` and
                    its cache in the user's folder, for every kernel (the
                    model's too)
==================  ===========================================================

It knows nothing of the model beyond the integers it is handed, and nothing of
the container beyond the byte strings it returns (spec §3).
"""
