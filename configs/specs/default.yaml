# Bounds every run should meet, whatever its scenario (hil check). A bound is a literal (must
# equal) or a mapping of min / max / abs_max; null removes a bound inherited through extends.
# Times in seconds, rates in hertz; "*" applies to every topic (rate figures only where the
# recorded graph gives the topic a rate).
run:
  truncated: false
  complete: true
  summary: true
  message_indexes: true
  statistics: true
  one_clock_domain: true
topics:
  "*":
    count: {min: 1}
    rate_ratio: {min: 0.95, max: 1.05}
    longest_gap_periods: {max: 3.0}
    seq_gaps: 0
    decode_failures: 0
    latency_p99_s: {max: 0.25}
