"""The ``.bst`` container: the mirror of ``spec/bst-format.md``.

==================  ===========================================================
module              holds (spec section)
==================  ===========================================================
``binary``          byte primitives: little-endian words, varints (§1), packed
                    strings and byte planes (§18)
``container``       the file: magic, version, chunk table, CRCs (§2)
``values``          what a file stores about the points: versions, chunk types,
                    kinds, flags, limits (§4-§11, §15, §16) and the value types
                    the model fills (``Header``, ``Shape``, ``Coded``, ``Segment``)
``bitstream``       the file's chunks of the points written and read: HEAD,
                    MODL, MASK, SHAP, stat (§4, §6-§8, §10, §11)
``labels``          LABL: the marker labels, text or front codes (§5)
``coefficients``    COEF: the segments' coefficients written and read (§9)
``layoutchunk``     CLAY: the source C3D's layout (§18)
``stored``          FILE: a stored file, the source itself (§19)
==================  ===========================================================

Elsewhere: symbol blocks (§3) in :mod:`bstcodec.coding.entropy`, channel
blocks (§12) in :mod:`bstcodec.coding.channels`, the C3D's other parts (§13)
in :mod:`bstcodec.extras`, ``EXAC`` (§14) and ``COPY`` (§17) beside the model
that makes them (:mod:`bstcodec.model.exact`, :mod:`bstcodec.model.copies`).
"""
