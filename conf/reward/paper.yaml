# Eq. 8-9 with Table 4's values, summed each step. Drop a term with ~reward.terms.NAME,
# re-weight it with reward.kN=..., scale the sum with reward.scale.
defaults:
  - base_reward
  - _self_
scale: 1.0
r1: -1000.0        # collision
r2: -1000.0        # leaving the map
k3: 10.0           # in-region bonus min(k3/d, cap)
cap: 1000.0
k4: 5.0            # orientation error [rad]
k5: 20.0           # orientation change per step [rad]
k6: 3.0            # distance [m]
terms:
  collision:
    _target_: omniexp.env.rewards.CollisionPenalty
    value: ${reward.r1}
  out_of_map:
    _target_: omniexp.env.rewards.OutOfMapPenalty
    value: ${reward.r2}
  target_region:
    _target_: omniexp.env.rewards.TargetRegionBonus
    k3: ${reward.k3}
    d0: ${env.d0}
    cap: ${reward.cap}
  orientation:
    _target_: omniexp.env.rewards.OrientationPenalty
    k4: ${reward.k4}
  orientation_change:
    _target_: omniexp.env.rewards.OrientationChangePenalty
    k5: ${reward.k5}
  distance:
    _target_: omniexp.env.rewards.DistancePenalty
    k6: ${reward.k6}
