# The paper's section-5 claims (Wang and Jin), one entry each: where the paper says it, the claim in one
# sentence, the rule it is judged by (kind: better, no_gain, matches, not_worse, slightly_better, drops,
# no_drop; trifinger_mj/study/claims.py says each rule), its endpoint (jump, late, ttt, early_eval, in, ood,
# drop, first_drop), the conditions a and b it compares (b: null, a's values alone: a drop), the comparisons
# shown beside it without changing its verdict (secondary), and a note the report prints.
claims:
  # 5.1.1 fine-tuning within the tasks (Figs 5-7)
  - number: "1"
    task: size
    section: "5.1.1"
    text: Whole-model transfer gives a jump start on task 1.
    kind: better
    endpoint: jump
    a: whole
    b: scratch
    secondary:
      - {endpoint: late, a: whole, b: scratch}
  - number: "2"
    task: size
    section: "5.1.1"
    text: Whole-model transfer converges faster than learning from scratch on task 1.
    kind: better
    endpoint: ttt
    a: whole
    b: scratch
  - number: "3"
    task: goal
    section: "5.1.1"
    text: Whole-model transfer gives a jump start on task 2.
    kind: better
    endpoint: jump
    a: whole
    b: scratch
  - number: "4"
    task: goal
    section: "5.1.1"
    text: Whole-model transfer converges faster than learning from scratch on task 2.
    kind: better
    endpoint: ttt
    a: whole
    b: scratch
  - number: "5"
    task: goal
    section: "5.1.1"
    text: Whole-model transfer reaches a higher asymptote than learning from scratch on task 2.
    kind: better
    endpoint: late
    a: whole
    b: scratch
    secondary:
      - {endpoint: in, a: whole, b: scratch}
  - number: "6"
    task: size
    section: "5.1.1"
    text: Policy-only transfer brings no significant gain on task 1.
    kind: no_gain
    endpoint: late
    a: policy
    b: scratch
    secondary:
      - {endpoint: jump, a: policy, b: scratch}
      - {endpoint: ttt, a: policy, b: scratch}
  - number: "7"
    task: goal
    section: "5.1.1"
    text: Policy-only transfer brings no significant gain on task 2.
    kind: no_gain
    endpoint: late
    a: policy
    b: scratch
    secondary:
      - {endpoint: jump, a: policy, b: scratch}
      - {endpoint: ttt, a: policy, b: scratch}
  - number: "8"
    task: mass
    section: "5.1.1"
    text: On task 3 (mass hidden) policy-only transfer does better than whole-model transfer.
    kind: better
    endpoint: late
    a: policy
    b: whole
  - number: "9"
    task: mass
    section: "5.1.1"
    text: "... and slightly better than the baseline."
    kind: slightly_better
    endpoint: late
    a: policy
    b: scratch
  - number: "10"
    task: mass
    section: "5.1.1"
    text: On task 3 whole-model transfer gives a jump start ...
    kind: better
    endpoint: jump
    a: whole
    b: scratch
  - number: "11"
    task: mass
    section: "5.1.1"
    text: "... then oscillates and ends below the baseline."
    kind: better
    endpoint: late
    a: scratch
    b: whole
  # 5.1.2 across tasks (Fig 8)
  - number: "12"
    task: goal
    section: "5.1.2"
    text: Across-task whole-model fine-tuning (from grasping) performs very similar to within-task whole-model fine-tuning on task 2.
    kind: matches
    endpoint: late
    a: across_whole
    b: whole
    secondary:
      - {endpoint: ttt, a: across_whole, b: whole}
  - number: "13"
    task: goal
    section: "5.1.2"
    text: The same holds for policy-only fine-tuning.
    kind: matches
    endpoint: late
    a: across_policy
    b: policy
    note: the paper says it of across-task fine-tuning in general; this row extends it to policy-only
  # 5.2 curricula, task 1 (Figs 9-11)
  - number: "14"
    task: size
    section: "5.2"
    text: The 3-stage curriculum boosts learning early on task 1 ...
    kind: better
    endpoint: early_eval
    a: three_stage
    b: scratch
    note: on the evaluations during training, which are on the target task
  - number: "15"
    task: size
    section: "5.2"
    text: "... but not the time to threshold ..."
    kind: no_gain
    endpoint: ttt
    a: three_stage
    b: scratch
  - number: "16"
    task: size
    section: "5.2"
    text: "... nor the asymptotic performance."
    kind: no_gain
    endpoint: late
    a: three_stage
    b: scratch
  - number: "17a"
    task: size
    section: "5.2"
    text: "Performance drops each time the 3-stage curriculum changes its sub-task on task 1: into the intermediate task ..."
    kind: drops
    endpoint: first_drop
    a: three_stage
    b: null
  - number: "17b"
    task: size
    section: "5.2"
    text: "... and into the advanced task."
    kind: drops
    endpoint: drop
    a: three_stage
    b: null
  - number: "18"
    task: size
    section: "5.2"
    text: The drop is larger for the 2-stage curriculum (switch at 1200) than for the 3-stage.
    kind: better
    endpoint: drop
    a: three_stage
    b: two_stage_middle
  - number: "19"
    task: size
    section: "5.2"
    text: The 2-stage switch at 1200 beats the switch at 800 on task 1.
    kind: better
    endpoint: late
    a: two_stage_middle
    b: two_stage_early
    secondary:
      - {endpoint: ttt, a: two_stage_middle, b: two_stage_early}
  - number: "20"
    task: size
    section: "5.2"
    text: The 2-stage switch at 1200 beats the switch at 1800 on task 1.
    kind: better
    endpoint: late
    a: two_stage_middle
    b: two_stage_late
    secondary:
      - {endpoint: ttt, a: two_stage_middle, b: two_stage_late}
  - number: "21"
    task: size
    section: "5.2"
    text: "All approaches beat the baseline on task 1 (Fig 11): whole-model fine-tuning."
    kind: better
    endpoint: late
    a: whole
    b: scratch
  - number: "22"
    task: size
    section: "5.2"
    text: "... the 3-stage curriculum."
    kind: better
    endpoint: late
    a: three_stage
    b: scratch
    note: "the same comparison as claim 16 with the opposite hypothesis: the paper's Fig 11 and its text disagree, and both are tested"
  - number: "23"
    task: size
    section: "5.2"
    text: "... the 2-stage curriculum (switch at 1200)."
    kind: better
    endpoint: late
    a: two_stage_middle
    b: scratch
    secondary:
      - {endpoint: ttt, a: two_stage_middle, b: scratch}
  - number: "24"
    task: size
    section: "5.2"
    text: "The 2-stage curriculum (1200) is the best strategy on task 1: against fine-tuning."
    kind: better
    endpoint: late
    a: two_stage_middle
    b: whole
  - number: "25"
    task: size
    section: "5.2"
    text: "... against the 3-stage curriculum."
    kind: better
    endpoint: late
    a: two_stage_middle
    b: three_stage
  # 5.2 curricula, task 2 (Fig 12)
  - number: "26"
    task: goal
    section: "5.2"
    text: On task 2 the 3-stage curriculum outperforms the 2-stage one.
    kind: better
    endpoint: late
    a: three_stage
    b: two_stage_middle
    note: the 2-stage switch at 1200, named before the runs
  - number: "27"
    task: goal
    section: "5.2"
    text: "On task 2 no curriculum improves on the baseline: the 3-stage."
    kind: no_gain
    endpoint: late
    a: three_stage
    b: scratch
  - number: "28"
    task: goal
    section: "5.2"
    text: "... the 2-stage (1200)."
    kind: no_gain
    endpoint: late
    a: two_stage_middle
    b: scratch
  - number: "29"
    task: goal
    section: "5.2"
    text: "Fine-tuning is the best strategy on task 2: against the 3-stage curriculum."
    kind: better
    endpoint: late
    a: whole
    b: three_stage
  - number: "30"
    task: goal
    section: "5.2"
    text: "... against the 2-stage curriculum."
    kind: better
    endpoint: late
    a: whole
    b: two_stage_middle
  # 5.2 curricula, task 3 (Fig 13)
  - number: "31"
    task: mass
    section: "5.2"
    text: "On task 3 the 2-stage curriculum switching at 400 is the best strategy: against the baseline."
    kind: better
    endpoint: late
    a: two_stage_400
    b: scratch
    secondary:
      - {endpoint: ttt, a: two_stage_400, b: scratch}
  - number: "32"
    task: mass
    section: "5.2"
    text: "... against fine-tuning (policy-only, the better one on task 3)."
    kind: better
    endpoint: late
    a: two_stage_400
    b: policy
  - number: "33"
    task: mass
    section: "5.2"
    text: "... against the switch at 800."
    kind: better
    endpoint: late
    a: two_stage_400
    b: two_stage_early
  - number: "34"
    task: mass
    section: "5.2"
    text: On task 3 the unobserved change brings no performance drop (switch at 400).
    kind: no_drop
    endpoint: drop
    a: two_stage_400
    b: null
  - number: "35a"
    task: mass
    section: "5.2"
    text: On task 3 the 3-stage curriculum's intermediate task at 400 does not improve on the 2-stage switch at 400 ...
    kind: no_gain
    endpoint: late
    a: three_stage
    b: two_stage_400
  - number: "35b"
    task: mass
    section: "5.2"
    text: "... nor does it soften the drop into the advanced task."
    kind: no_gain
    endpoint: drop
    a: three_stage
    b: two_stage_400
  - number: "36"
    task: mass
    section: "5.2"
    text: The 3-stage curriculum softens the drop against a direct switch at 800 on task 3.
    kind: better
    endpoint: drop
    a: three_stage
    b: two_stage_early
  # 5.3 evaluation (the paper's evaluation figure)
  - number: "37"
    task: size
    section: "5.3"
    text: "Transfer generalizes at least as well as the baseline on task 1 (OOD): whole-model."
    kind: not_worse
    endpoint: ood
    a: whole
    b: scratch
    secondary:
      - {endpoint: in, a: whole, b: scratch}
  - number: "38"
    task: size
    section: "5.3"
    text: "... the 3-stage curriculum."
    kind: not_worse
    endpoint: ood
    a: three_stage
    b: scratch
  - number: "39"
    task: size
    section: "5.3"
    text: "The 2-stage curriculum (1200) is the most robust and generalizable on task 1: against the baseline."
    kind: better
    endpoint: ood
    a: two_stage_middle
    b: scratch
    secondary:
      - {endpoint: in, a: two_stage_middle, b: scratch}
  - number: "40"
    task: size
    section: "5.3"
    text: "... against fine-tuning."
    kind: better
    endpoint: ood
    a: two_stage_middle
    b: whole
  - number: "41"
    task: size
    section: "5.3"
    text: "... against the 3-stage curriculum."
    kind: better
    endpoint: ood
    a: two_stage_middle
    b: three_stage
  - number: "42"
    task: goal
    section: "5.3"
    text: Fine-tuning generalizes at least as well as the baseline on task 2 (OOD).
    kind: not_worse
    endpoint: ood
    a: whole
    b: scratch
  - number: "43"
    task: goal
    section: "5.3"
    text: The 3-stage curriculum generalizes better than the baseline on task 2 (OOD).
    kind: better
    endpoint: ood
    a: three_stage
    b: scratch
    secondary:
      - {endpoint: in, a: three_stage, b: scratch}
  - number: "44"
    task: mass
    section: "5.3"
    text: "Policy-only fine-tuning generalizes better than the baseline on task 3: in distribution."
    kind: better
    endpoint: in
    a: policy
    b: scratch
  - number: "45"
    task: mass
    section: "5.3"
    text: "... out of distribution."
    kind: better
    endpoint: ood
    a: policy
    b: scratch
  - number: "46"
    task: mass
    section: "5.3"
    text: "... and better than the 3-stage curriculum: in distribution."
    kind: better
    endpoint: in
    a: policy
    b: three_stage
  - number: "47"
    task: mass
    section: "5.3"
    text: "... out of distribution."
    kind: better
    endpoint: ood
    a: policy
    b: three_stage
  - number: "48"
    task: mass
    section: "5.3"
    text: The 2-stage curriculum (400) generalizes at least as well as the baseline on task 3.
    kind: not_worse
    endpoint: ood
    a: two_stage_400
    b: scratch
  - number: "49"
    task: mass
    section: "5.3"
    text: "... and so does the 3-stage curriculum (\"all the transfer learning methods\", task 2 aside)."
    kind: not_worse
    endpoint: ood
    a: three_stage
    b: scratch
    secondary:
      - {endpoint: in, a: three_stage, b: scratch}
