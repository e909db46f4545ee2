# expect: not valid YAML
? [a, b]
: 1
