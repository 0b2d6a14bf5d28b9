name: none
mode: none
source: null
warmup_with_policy: true
