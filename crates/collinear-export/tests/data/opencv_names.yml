%YAML 1.2
---
image_names:
   - ""
   - plain
   - "a\nb"
   - "a\r\nb"
   - "tab\there"
   - "q\"uote"
   - "s\'ingle"
   - "back\\slash"
   - "col: on"
   - "# hash"
   - "a # b"
   - " lead"
   - trail 
   - "<lt>&amp;]]>"
   - "del"
   - "ctl\x01\x1f"
   - "ünï©ødé ✓ 𝄞"
   - " lsnel"
   - "- item"
   - "[a, b]"
   - "quoted"
   - "<![CDATA[x]]>"
   - "&#x0a;"
   - "\\x41\\n"
   - "% %YAML"
   - "---"
   - "key: value # c"
