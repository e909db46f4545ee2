# expect: must be a mapping

