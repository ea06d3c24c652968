"""The reward-shaping navigation paper (``000_67690eca70a05920``)."""
