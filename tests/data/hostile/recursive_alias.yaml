# expect: nested
name: &a [*a]
