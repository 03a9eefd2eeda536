"""Pieces shared by codecs: the Correspondence result, binarization, masks."""

from lightscan.decode.correspondence import Correspondence

__all__ = ["Correspondence"]
