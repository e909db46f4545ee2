# expect: not a UTF-8 text file
name: café
