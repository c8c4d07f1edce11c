# The previous method [16]: position only, no orientation terms.
defaults:
  - paper
  - _self_
terms:
  orientation: null
  orientation_change: null
