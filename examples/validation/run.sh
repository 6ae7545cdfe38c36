#!/usr/bin/env bash
# The validation campaigns of docs/validation.md, each a capswim sweep or critical search.
# Every command resumes: run it again and finished runs are reused. The runs committed under
# examples/validation/results (kept with results/keep.sh) are reused too: before a campaign,
# seed.py copies its finished kept runs into OUT (those OUT lacks), and capswim reads them
# instead of running them (RESULTS= runs everything anew).
#
#   bash examples/validation/run.sh CAMPAIGN...     (from the repository root)
#
# Campaigns:
#   shear3 shear4 shear5   capsule-in-shear damage benchmark: onset and rupture Ca_shear
#   ca0_32 ca0_43 ca0_53   Ca_0 of pusher, neutral, puller (beta = -3, 0, 3), theta = 30 deg,
#                          at levels (3, 2), (4, 3), (5, 3)
#   theta_43               Ca_0 at (4, 3) at theta = 10 and 45 deg, pusher, neutral and
#                          puller (theta = 30 deg is ca0_43)
#   sensitivity            (4, 3): repulsion distance, tolerance, alpha1, volume correction
#   contact_43             (4, 3): the squirmer's true clearance, node-to-node against surface
#   contact_53             (5, 3): the puller at Ca = 0.2, node-to-node against surface
#   sphere_43              (4, 3): the sphere law's first contacts, neutral (Ca 0.1-0.4) and
#                          puller (0.1-0.2)
#   ca0_43_sphere          (4, 3): the pusher's Ca_0 with the sphere law, to 0.005
#   sphere_stall           (4, 3): the neutral stall (Ca = 0.05) with the sphere law by integrator,
#                          against the fixed reference step
#   sphere_53              (5, 3): the puller at Ca = 0.15 with the sphere law (hours a run)
#   sphere_53_contacts     (5, 3): the sphere law's first contacts, neutral (Ca 0.1-0.4) and
#                          puller (0.1, 0.2)
#   sphere_load_43         (4, 3): sphere_43 with the pressure loaded consistently
#                          (repulsion.sphere_load = "consistent")
#   sphere_load_53         (5, 3): the same, the neutral squirmer at 0.3 and 0.4, the puller at 0.2
#   sphere_load_53_stall   (5, 3): the puller's stall at Ca = 0.15 to t = 150, consistent load,
#                          timed (98 minutes with THREADS=2 WORKERS=1)
#   sensitivity_fixed      (4, 3): the fixed reference step and half of it (the costly part)
#   fields                 (4, 3): static field on a pusher at Ca = 0.07, rotating fields
#   bending                (4, 3): the bending schemes (fit, cotangent) on a pusher and a
#                          neutral case, and the bending modulus varied on the pusher
#   ca0_32_fit             Ca_0 of the pusher at (3, 2) with capsule.bending_scheme = "fit"
#   tolerance              (4, 3): the adaptive tolerance 1e-2 against the default 1e-3
#   ca0_32_vc              Ca_0 of the three modes at (3, 2) with the volume correction on
#                          (numerics.volume_correction = true)
#   ca0_43_vc              the neutral squirmer's and the puller's at (4, 3), corrected
#   stall_fixed            (4, 3): a head-on stall (neutral, Ca = 0.05) to t = 8, adaptive
#                          against the fixed reference step
#   step_53                (5, 3): a pusher's first sliding contact (Ca = 0.15) to t = 6,
#                          adaptive against the fixed reference step
#   shear_d12              the neo-Hookean capsule in shear: D12 at gammadot t = 8 against the
#                          published values, levels 3 and 4, the volume correction off and on
#   shear_d12_conv         its convergence at Ca_shear = 0.15 and 0.6: level 5, tolerance 1e-4,
#                          the span doubled
#   audit_43               (4, 3): the pusher's Ca_0 (to 0.005) with each open choice of the
#                          reference description changed alone from the paper preset, and the
#                          onset of damage of each (onset_<choice>); one search:
#                          audit_43_<choice> (names in AUDIT below; docs/validation.md 5)
#   midpoint_43            (4, 3): the audit's time integration at the pusher's low end
#                          (Ca 0.17875, to t = 16), adaptive against the fixed reference step
#   audit_53               (5, 3): the choice that moves Ca_0 most at (4, 3), the bending
#                          length, over the first contacts (Ca 0.21 to 0.25 to t = 8)
#   audit_53_bending       (5, 3): the second, the bending modulus zero, over the first
#                          contacts (Ca 0.15 to 0.19 to t = 8, beside the paper preset)
#
# Every campaign but "bending" uses capsule.bending_scheme = "cotangent" (the default, with
# which they were measured; the critical searches set it explicitly); "bending" compares it
# with "fit" (docs/validation.md).
#
# Environment: OUT (default runs/validation), WORKERS (Dask workers, default 1; a critical
# search then runs WORKERS values at a time), THREADS (Numba threads per run, default 1),
# RESULTS (the committed runs to reuse, default examples/validation/results; empty: none),
# PYTHON (default python).
set -euo pipefail
OUT=${OUT:-runs/validation}
WORKERS=${WORKERS:-1}
THREADS=${THREADS:-1}
HERE=${VALIDATION_DIR:-$(cd "$(dirname "$0")" && pwd)}   # (a copy run elsewhere sets it)
EXAMPLES=$(dirname "$HERE")
RESULTS=${RESULTS-$HERE/results}
PYTHON=${PYTHON:-python}
CLUSTER=(--workers "$WORKERS" --threads "$THREADS")

seed() {              # seed OUT_NAME [SWEEP_FILE]: the committed runs into OUT (seed.py)
    [ -n "$RESULTS" ] || return 0
    local code=0
    "$PYTHON" "$HERE/seed.py" "$RESULTS" "$OUT" "$@" || code=$?
    [ "$code" -eq 0 ] || failed "$1" "$code"
    return "$code"
}

critical() {          # critical OUT_NAME CONFIG LOW HIGH TOL [capswim critical options...]
    local name=$1 config=$2 low=$3 high=$4 tol=$5
    shift 5
    seed "$name" || return 0
    capswim critical "$config" --low "$low" --high "$high" --tol "$tol" \
        --out "$OUT/$name" "${CLUSTER[@]}" --set capsule.bending_scheme=cotangent "$@" \
        || failed "$name" $?
}

STATUS=0
failed() {            # failed NAME EXIT: report it, go on with the others, exit with it at the end
    echo "campaign $1: exit $2 (see above)" >&2
    [ "$2" -gt "$STATUS" ] && STATUS=$2
    return 0
}

sweep() {             # sweep SWEEP_FILE OUT_NAME
    seed "$2" "$1" || return 0
    capswim sweep "$1" --out "$OUT/$2" "${CLUSTER[@]}" || failed "$2" $?
}

shear() {             # shear LEVEL ONSET_LOW ONSET_HIGH RUPTURE_LOW RUPTURE_HIGH [options...]
    local level=$1 olo=$2 ohi=$3 rlo=$4 rhi=$5
    shift 5
    critical "shear_onset_L$level" "$EXAMPLES/09_shear_damage.toml" "$olo" "$ohi" 0.02 \
        --criterion damaged --set "capsule.mesh_level=$level" "$@"
    critical "shear_rupture_L$level" "$EXAMPLES/09_shear_damage.toml" "$rlo" "$rhi" 0.02 \
        --criterion ruptured --set "capsule.mesh_level=$level" "$@"
}

ca0() {               # ca0 LEVEL_NAME TOL "BETA:LOW:HIGH ..." [capswim critical options...]
    local name=$1 tol=$2 brackets=$3 item beta low high
    shift 3
    for item in $brackets; do
        IFS=: read -r beta low high <<< "$item"
        critical "ca0_${name}_beta$beta" "$EXAMPLES/08_critical.toml" "$low" "$high" "$tol" \
            --set "squirmer.beta=$beta" "$@"
    done
}

theta() {
    # brackets from single runs of the ninth session (docs/validation.md 3): the pusher at
    # theta = 10 deg ruptures at 0.1 (t = 6.4) and is damaged to t = 150 at 0.085; the neutral
    # squirmer ruptures at 0.065 at 10 deg and at 0.0725 at 45 deg (0.065 stalls damaged there),
    # the puller at 0.035 at both. The low ends of the neutral squirmer and the puller are
    # guesses at or below the theta = 30 deg stalls (each a head-on stall of 5-7 hours); the
    # search checks both ends, and a wrong guess stops with exit 2 saying which end to move.
    # (theta = 30 deg is campaign ca0_43: the same searches)
    local level=(--preset paper --set capsule.mesh_level=4) item th low high beta
    for item in -3:10:0.085:0.1 -3:45:0.1:0.34 0:10:0.0575:0.065 0:45:0.065:0.0725 \
                3:10:0.0275:0.035 3:45:0.0275:0.035; do
        IFS=: read -r beta th low high <<< "$item"
        critical "theta_43_beta${beta}_theta$th" "$EXAMPLES/08_critical.toml" "$low" "$high" 0.01 \
            --set "squirmer.beta=$beta" --set "squirmer.theta_deg=$th" "${level[@]}"
    done
}

# The audit (docs/validation.md 5): NAME:LOW:HIGH:OVERRIDES (";"-separated), each choice
# changed alone from the paper preset at levels (4, 3), the pusher at theta = 30 deg. The
# brackets are around the baseline's (0.175, 0.1825], widened where a choice may move Ca_0
# far (the search checks both ends and says which to move). "onset_*" search the onset of
# damage instead (--criterion damaged; a run stops at its first damage).
AUDIT=(
    base:0.175:0.19:
    force_elastic:0.15:0.3:repulsion.force_unit=elastic
    bending_ac:0.15:0.4:capsule.bending_length=capsule
    gauss:0.15:0.22:numerics.off_surface=gauss
    pairs_all:0.17:0.2:repulsion.pairs=all
    damage_nodes:0.16:0.24:capsule.damage_at=nodes
    alpha1_half:0.16:0.19:repulsion.alpha1=500
    alpha1_double:0.17:0.2:repulsion.alpha1=2000
    bending_zero:0.145:0.18:capsule.bending=0
    bending_half:0.155:0.185:capsule.bending=0.005
    pairs_capsule:0.17:0.2:repulsion.pairs=capsule
    pairs_both:0.17:0.2:repulsion.pairs=both
    fit:0.17:0.2:capsule.bending_scheme=fit
    volume_correction:0.1725:0.1875:numerics.volume_correction=true
    # the radius of the near-singular treatment tripled: in a pressed contact the velocities
    # depend on it and converge only by about 9 edges (docs/validation.md 5, "The near-singular
    # radius")
    radius9:0.15:0.24:numerics.near_singular_radius=9
    onset_base:0.06:0.175:
    # the onset of each choice, with the overrides of the choice's entry above: from 0.1
    # (below the baseline's onset, (0.1283, 0.1319]) to the lowest damaged value of its rupture
    # search (without bending the pusher is already damaged at 0.1: from 0.06); with
    # force_unit = elastic the repulsion is alpha1 / Ca, so a low Ca is a stiff, slow run
    # (0.1: t = 4.5 in 23 minutes, then steps of 6e-4 in the sliding contact, some 12 hours
    # to t = 150; at 0.15 its rupture search's run took 39 minutes): from 0.125, near the
    # baseline's onset (if 0.125 is damaged the search says so: go on from lower)
    onset_force_elastic:0.125:0.15:
    onset_bending_ac:0.15:0.2125:
    onset_gauss:0.1:0.15:
    onset_pairs_all:0.1:0.17:
    onset_damage_nodes:0.1:0.16:
    onset_alpha1_half:0.1:0.16:
    onset_alpha1_double:0.1:0.17:
    onset_bending_zero:0.06:0.145:
    onset_bending_half:0.1:0.155:
    onset_pairs_capsule:0.1:0.17:
    onset_pairs_both:0.1:0.17:
    onset_fit:0.1:0.17:
    onset_volume_correction:0.1:0.1725:
    # the reference's fixed step: about 50 times the adaptive cost (a run below the
    # threshold some 8 core-hours), so last
    midpoint:0.175:0.1825:run.integrator=midpoint
)

overrides() {         # overrides CHOICE: the ";"-separated overrides of an AUDIT entry
    local item name low high sets
    for item in "${AUDIT[@]}"; do
        IFS=: read -r name low high sets <<< "$item"
        [ "$name" = "$1" ] && { echo "$sets"; return; }
    done
}

audit() {             # audit CHOICE|all
    local item name low high sets extra found=no
    for item in "${AUDIT[@]}"; do
        IFS=: read -r name low high sets <<< "$item"
        [ "$1" = all ] || [ "$1" = "$name" ] || continue
        found=yes
        extra=(--preset paper --set capsule.mesh_level=4 --set squirmer.beta=-3)
        if [[ $name == onset_* ]]; then sets=$(overrides "${name#onset_}"); fi
        IFS=';' read -ra sets <<< "$sets"
        for item in "${sets[@]}"; do extra+=(--set "$item"); done
        if [[ $name == onset_* ]]; then
            extra+=(--criterion damaged --set run.stop_on_damage=true)
        fi
        critical "audit_43_$name" "$EXAMPLES/08_critical.toml" "$low" "$high" 0.005 "${extra[@]}"
    done
    if [ $found = no ]; then
        echo "unknown audit choice '$1'; allowed: ${AUDIT[*]%%:*}" >&2
        exit 2
    fi
}

[ $# -ge 1 ] || { awk 'NR > 1 && !/^#/ { exit } NR > 1' "$0"; exit 2; }   # the header
for campaign in "$@"; do
    case $campaign in
        shear3) shear 3 0.1 0.5 0.3 1.0 ;;
        shear4) shear 4 0.1 0.5 0.3 1.0 ;;
        # level 5 (30 times a level-4 run): brackets around the level-3 and 4 thresholds
        # (the search checks both ends), far-field sums in mixed precision
        shear5) shear 5 0.3625 0.4 0.68 0.74 --set 'numerics.precision="mixed"' ;;
        ca0_32) ca0 32 0.01 "-3:0.05:0.3 0:0.05:0.3 3:0.05:0.3" ;;
        # finer levels: brackets around the level-(3, 2) values (the search checks both
        # ends; a wrong guess stops with exit 2 and says which end to move)
        # (neutral and puller: 0.065 and 0.035 already rupture at (4, 3), at t = 5.4 and 4.8,
        # far below (3, 2)'s 0.10; the low ends 0.0575 and 0.0275 are steady head-on contacts
        # from t = 5 where the adaptive step stays at 1e-3 to 5e-3: 5-7 hours each to t = 150,
        # docs/model.md 7.8. Each bracket is 0.0075 wide, so a search runs just its two ends;
        # if a low end ruptures late, the search says so (exit 2): go on from 0.05 and 0.02.)
        ca0_43) ca0 43 0.01 "-3:0.13:0.21 0:0.0575:0.065 3:0.0275:0.035" \
                    --preset paper --set capsule.mesh_level=4 ;;
        # (5, 3): far-field sums in mixed precision (as shear5; 0.6-0.7 of the float64 cost,
        # d_max within 1e-4 relative, docs/performance.md)
        # (tenth session: the puller ruptures at 0.2 and stalls damaged at 0.15, the neutral
        # squirmer ruptures at 0.4 and stalls damaged at 0.3, docs/validation.md 2)
        ca0_53) ca0 53 0.02 "-3:0.13:0.21 0:0.3:0.4 3:0.15:0.2" --preset paper \
                    --set 'numerics.precision="mixed"' ;;
        theta_43) theta ;;
        sensitivity) sweep "$HERE/sensitivity.toml" sensitivity ;;
        contact_43) sweep "$HERE/contact_43.toml" contact_43 ;;
        contact_53) sweep "$HERE/contact_53.toml" contact_53 ;;
        sphere_43) sweep "$HERE/sphere_43.toml" sphere_43 ;;
        sphere_stall) sweep "$HERE/sphere_stall.toml" sphere_stall ;;
        sphere_53) sweep "$HERE/sphere_53.toml" sphere_53 ;;
        sphere_53_contacts) sweep "$HERE/sphere_53_contacts.toml" sphere_53_contacts ;;
        sphere_load_43) sweep "$HERE/sphere_load_43.toml" sphere_load_43 ;;
        sphere_load_53) sweep "$HERE/sphere_load_53.toml" sphere_load_53 ;;
        sphere_load_53_stall) sweep "$HERE/sphere_load_53_stall.toml" sphere_load_53_stall ;;
        # bracket: the surface distance's (0.18, 0.185] widened (the search checks both ends)
        ca0_43_sphere) ca0 43_sphere 0.005 "-3:0.15:0.22" --preset paper \
                           --set capsule.mesh_level=4 --set repulsion.distance=sphere ;;
        sensitivity_fixed) sweep "$HERE/sensitivity_fixed.toml" sensitivity_fixed ;;
        fields) sweep "$HERE/fields.toml" fields ;;
        bending) sweep "$HERE/bending.toml" bending ;;
        tolerance) sweep "$HERE/tolerance.toml" tolerance ;;
        stall_fixed) sweep "$HERE/stall_fixed.toml" stall_fixed ;;
        step_53) sweep "$HERE/step_53.toml" step_53 ;;
        shear_d12) sweep "$HERE/shear_d12.toml" shear_d12 ;;
        shear_d12_conv) sweep "$HERE/shear_d12_conv.toml" shear_d12_conv ;;
        audit_43) audit all ;;
        audit_53) sweep "$HERE/audit_53.toml" audit_53 ;;
        midpoint_43) sweep "$HERE/midpoint_43.toml" midpoint_43 ;;
        audit_53_bending) sweep "$HERE/audit_53_bending.toml" audit_53_bending ;;
        audit_43_*) audit "${campaign#audit_43_}" ;;
        # a later --set wins: the fit scheme instead of the campaigns' cotangent
        ca0_32_fit) critical ca0_32_fit_beta-3 "$EXAMPLES/08_critical.toml" 0.13 0.21 0.01 \
                        --set squirmer.beta=-3 --set capsule.bending_scheme=fit ;;
        # a head-on stall inflates the capsule without the correction (+35 % by t = 70 for
        # the puller at Ca = 0.105): how much of Ca_0 is the volume drift's (validation.md 2)
        ca0_32_vc) ca0 32_vc 0.01 "-3:0.13:0.21 0:0.09:0.21 3:0.09:0.21" \
                       --set numerics.volume_correction=true ;;
        # (the corrected puller ruptures at 0.05 already, at t = 3.03: from 0.02, whose
        # midpoint with 0.08 is that run)
        ca0_43_vc) ca0 43_vc 0.01 "0:0.05:0.08 3:0.02:0.08" --preset paper \
                       --set capsule.mesh_level=4 --set numerics.volume_correction=true ;;
        *) echo "unknown campaign '$campaign'; see: bash $0" >&2; exit 2 ;;
    esac
done
exit $STATUS
