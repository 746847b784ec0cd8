"""The model: what a recording is approximated by, and how large and how exact.

==================  ===========================================================
module              holds
==================  ===========================================================
``bases``           the DCT trajectory basis and the PCA shape basis
``bilinear``        analysis (S → mean, B, C per segment) and synthesis (back)
``runs``            mask-adaptive DCT runs for gappy markers (identity basis)
``copies``          samples that repeat another marker's at a lag (``COPY``)
``budget``          the solvers: smallest file under an RMSE, best under a size
``quantisation``    scalar quantisers and the steps of the model's parts
``encoder``         from an analysis and a plan to the values a file stores
``exact``           lossless residuals and a bound on every sample's error
``stream``          long recordings in bounded memory, block by block
``kernels``         the compiled (numba) loops of the above, loaded only on
                    the paths that run them (compiled as the coder's)
==================  ===========================================================

Data flows reader → model → coding → format. The model fills the value types
the format stores (``Coded``, ``Header``, ``Segment``) and sizes its choices with
the coder's tables; it never imports the container or the applications.
"""
