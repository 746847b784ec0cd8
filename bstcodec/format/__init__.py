"""The ``.bst`` container: the mirror of ``spec/bst-format.md``.

==================  ===========================================================
module              holds (spec section)
==================  ===========================================================
``binary``          byte primitives: little-endian words, varints (§1)
``container``       the file: magic, version, chunk table, CRCs (§2)
``bitstream``       the chunk payloads of the points: HEAD, LABL, MODL, MASK,
                    SHAP, COEF, stat (§4-§11, §15, §16), and the value types
                    the model fills (``Header``, ``Coded``, ``Segment``)
==================  ===========================================================

Elsewhere: symbol blocks (§3) in :mod:`bstcodec.coding.entropy`, channel
blocks (§12) in :mod:`bstcodec.coding.channels`, the C3D's other parts (§13)
in :mod:`bstcodec.extras`, ``EXAC`` (§14) and ``COPY`` (§17) beside the model
that makes them (:mod:`bstcodec.model.exact`, :mod:`bstcodec.model.copies`).
"""
