# expect: must be a mapping
- 1
- 2
